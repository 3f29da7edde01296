"""The base of the federated algorithms: N nodes, one epoch API, SB3's ``learn``, logging, save/load.

:class:`FederatedAlgorithm` is to :class:`~sb3_fed.fedpg.FedPG` and
:class:`~sb3_fed.svrpg.IndependentSVRPG` what SB3's ``OnPolicyAlgorithm`` is to PPO and A2C:
the loop and the bookkeeping, while each sibling says what its local round and its server
update are. One epoch c is

====================================  =====================================================
method                                what it does
====================================  =====================================================
:meth:`~FederatedAlgorithm.begin_epoch`   c <- c + 1, draw B^(c), snapshot theta_tilde (Alg. 1 line 2); returns the :class:`~sb3_fed.local_round.EpochPlan`
:meth:`~FederatedAlgorithm.local_round`   the nodes' part (Alg. 1 lines 4-11): returns a :class:`~sb3_fed.local_round.LocalRound`
:meth:`~FederatedAlgorithm.server_update` the satellite's part (Alg. 1 lines 12-20) on a LocalRound
:meth:`~FederatedAlgorithm.end_epoch`     SB3's ``on_step``, the log; False when training should stop
====================================  =====================================================

and :meth:`~FederatedAlgorithm.learn` is :meth:`~FederatedAlgorithm.begin_training`, those four
calls per epoch, then :meth:`~FederatedAlgorithm.end_training`. A remote federation (the Flower
``ServerApp``) calls the same public methods, with a ``LocalRound`` assembled from its clients'
replies in place of :meth:`local_round`.
"""

from __future__ import annotations

import io
import pathlib
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, ConvertCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.type_aliases import MaybeCallback, Schedule
from torch import nn

from sb3_fed.callbacks import (
    EpochData,
    FedCallbackList,
    FedProgressBarCallback,
    LocalGradientsData,
    adapt_progress_bars,
    dispatch,
    epoch_locals,
)
from sb3_fed.common.checks import check_positive_int, check_range, check_rate
from sb3_fed.common.constants import PAPER_TRACES
from sb3_fed.common.federation import Federation
from sb3_fed.common.step_sizes import update_learning_rate
from sb3_fed.credit import CREDIT_RULES, CreditAssignment, make_credit
from sb3_fed.estimators import IW_MODES, check_finite
from sb3_fed.fedpg.policies import FedPolicy, policy_aliases
from sb3_fed.gpomdp import GPOMDPEstimator
from sb3_fed.local_round import EpochPlan, LocalEstimator, LocalRound, NodeTask
from sb3_fed.master import INNER_LOOP_CONVENTIONS, MasterStep, SVRPGMaster
from sb3_fed.personalization import PersonalizationResult
from sb3_fed.rollout import FederatedVecEnv, TraceBatch
from sb3_fed.seeding import NODE_SEEDINGS, node_sample_seeds

SelfFederated = TypeVar("SelfFederated", bound="FederatedAlgorithm")

#: The paper's training budget (Sec. V.A): 3 x 10^4 experience traces, local and master together.
PAPER_TRACE_BUDGET = PAPER_TRACES


def check_local_batch(local_batch: Any) -> tuple[int, int]:
    """:return: (low, high) of B ~ U{low..high} (an int gives a fixed B); ValueError naming ``local_batch``."""
    if isinstance(local_batch, int | np.integer) and not isinstance(local_batch, bool):
        value = check_positive_int("local_batch", local_batch)
        return value, value
    return check_range("local_batch", local_batch, check_positive_int)


def is_multi(env: Any) -> bool:
    """Whether ``env`` already says how many nodes there are (a list, a federation)."""
    return isinstance(env, list | tuple | FederatedVecEnv | Federation)


def check_estimator_settings(
    gamma: Any, advantage_eps: Any, iw: Any, iw_clip: Any, inner_loop: Any, node_seeding: Any
) -> None:
    """ValueError naming the first estimator setting out of its range."""
    if isinstance(gamma, bool) or not isinstance(gamma, float | int) or not 0.0 < gamma <= 1.0:
        raise ValueError(f"gamma must be in (0, 1], got {gamma!r}")
    if not isinstance(advantage_eps, float | int) or not advantage_eps > 0:
        raise ValueError(f"advantage_eps must be a positive float, got {advantage_eps!r}")
    if iw not in IW_MODES:
        raise ValueError(f"iw must be one of {IW_MODES}, got {iw!r}")
    if iw_clip is not None and (not isinstance(iw_clip, float | int) or not iw_clip >= 1.0):
        raise ValueError(f"iw_clip must be None or a float >= 1, got {iw_clip!r}")
    if inner_loop not in INNER_LOOP_CONVENTIONS:
        raise ValueError(f"inner_loop must be one of {INNER_LOOP_CONVENTIONS}, got {inner_loop!r}")
    if node_seeding not in NODE_SEEDINGS:
        raise ValueError(f"node_seeding must be one of {NODE_SEEDINGS}, got {node_seeding!r}")


class FederatedAlgorithm(OnPolicyAlgorithm):
    """
    Base class of the federated algorithms (see the module docstring); not used directly.

    Subclasses implement :meth:`local_round` and :meth:`server_update`, and may override
    :meth:`_make_node_policies` and :meth:`_make_local_estimator`. The constructor's arguments
    are documented on :class:`~sb3_fed.fedpg.FedPG`.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = policy_aliases
    policy: FedPolicy
    env: FederatedVecEnv | None

    def __init__(
        self,
        policy: str | type[BasePolicy],
        env: Any,
        learning_rate: float | Schedule,
        local_batch: int | tuple[int, int],
        master_batch: int,
        gamma: float,
        normalize_advantage: bool,
        advantage_eps: float,
        iw: str,
        iw_clip: float | None,
        inner_loop: str,
        node_seeding: str,
        credit: str | CreditAssignment,
        n_nodes: int | None,
        env_kwargs: dict[str, Any] | None,
        max_episode_steps: int | None,
        stats_window_size: int,
        tensorboard_log: str | None,
        monitor_wrapper: bool,
        policy_kwargs: dict[str, Any] | None,
        verbose: int,
        seed: int | None,
        device: th.device | str,
    ):
        local_batch = check_local_batch(local_batch)
        master_batch = check_positive_int("master_batch", master_batch)
        check_rate("learning_rate", learning_rate)
        check_estimator_settings(gamma, advantage_eps, iw, iw_clip, inner_loop, node_seeding)
        if not isinstance(credit, CreditAssignment) and credit not in CREDIT_RULES:
            raise ValueError(f"credit must be one of {CREDIT_RULES} or a CreditAssignment, got {credit!r}")
        if max_episode_steps is not None:
            max_episode_steps = check_positive_int("max_episode_steps", max_episode_steps)
        if n_nodes is not None:
            n_nodes = check_positive_int("n_nodes", n_nodes)
        if env is not None and not isinstance(env, FederatedVecEnv):
            env = FederatedVecEnv.from_spec(env, n_nodes, env_kwargs, monitor_wrapper)

        super().__init__(
            policy,
            env,  # type: ignore[arg-type]
            learning_rate=learning_rate,
            n_steps=1,  # unused: the nodes sample whole traces, B per node and epoch
            gamma=gamma,
            gae_lambda=1.0,
            ent_coef=0.0,
            vf_coef=0.0,
            max_grad_norm=float("inf"),
            use_sde=False,
            sde_sample_freq=-1,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            monitor_wrapper=monitor_wrapper,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
            supported_action_spaces=(
                spaces.Box,
                spaces.Discrete,
                spaces.MultiDiscrete,
                spaces.MultiBinary,
                spaces.Dict,
            ),
        )
        self.local_batch = local_batch
        self.master_batch = master_batch
        self.normalize_advantage = normalize_advantage
        self.advantage_eps = float(advantage_eps)
        self.iw = iw
        self.iw_clip = iw_clip
        self.inner_loop = inner_loop
        self.node_seeding = node_seeding
        self.credit = credit
        self.env_kwargs = env_kwargs
        self.max_episode_steps = max_episode_steps
        self.n_nodes = env.n_nodes if env is not None else n_nodes

        # Training state (saved with the model; _setup_model keeps what load() restored).
        self.num_traces = 0
        self._n_epochs = 0
        self._partition: np.ndarray | None = None
        self._rng: np.random.Generator | None = None
        self._node_seed: int | None = None
        self._master_batches = 0
        self._epoch_local_batch = 0
        self._callback: BaseCallback | None = None
        self._stop_requested = False
        self._total_timesteps_budget: int | None = None
        self._total_traces: int | None = None
        self._plan: EpochPlan | None = None
        self._epoch_metrics: dict[str, Any] = {}

    # --- construction ---------------------------------------------------------------------

    def _setup_model(self) -> None:
        """Seeds, the global policy and the nodes' policies, the snapshot, the estimator and the master."""
        self.local_batch = tuple(self.local_batch)  # (JSON turns tuples into lists on save)
        self._setup_lr_schedule()
        BaseAlgorithm.set_random_seed(self, self.seed)
        if self._rng is None:
            self._rng = np.random.default_rng(self.seed)
        if self.node_seeding == "per_node" and self._node_seed is None:
            self._node_seed = int(self._rng.integers(0, 2**31 - 1)) if self.seed is None else int(self.seed)
        if self.n_nodes is None:
            raise ValueError("n_nodes: cannot build a federated model without an env or n_nodes")
        self._setup_policies()
        self._snapshot_policy.set_training_mode(False)
        self._setup_estimators()

    def _setup_estimators(self) -> None:
        """The GPOMDP estimator (nodes and master alike), the local round's strategy and the master."""
        credit = getattr(self, "credit", "joint")  # models saved before the argument have the paper's
        if self.env is None and not isinstance(credit, CreditAssignment):
            credit = "joint"  # no env to read the declaration from: prediction only, set_env() rebuilds
        self.gpomdp = GPOMDPEstimator(
            gamma=self.gamma,
            normalize_advantage=self.normalize_advantage,
            advantage_eps=self.advantage_eps,
            max_episode_steps=self.max_episode_steps,
            local_update=self._local_update_enabled(),
            credit=make_credit(credit, self.env),
        )
        self.local_estimator = self._make_local_estimator()
        self._master = SVRPGMaster(self.gpomdp, iw=self.iw, iw_clip=self.iw_clip, inner_loop=self.inner_loop)

    def _setup_policies(self) -> None:
        """The global policy, ``node_policies`` and ``_snapshot_policy`` (FedPolicy nodes)."""
        self.policy = self._make_policy(self.lr_schedule)
        if not hasattr(self.policy, "layer_groups"):
            raise ValueError(
                f"policy: {self.policy_class.__name__} has no layer_groups(); FedPG needs a FedPolicy "
                "(sb3_fed.fedpg.policies)"
            )
        self._layer_groups = self.policy.layer_groups()
        self._n_layers = len(self._layer_groups)
        self._param_names = [name for name, _ in self.policy.named_parameters()]
        self.node_policies = nn.ModuleList(self._make_node_policies())
        self._snapshot_policy = self._make_policy(self.lr_schedule)

    def _make_policy(self, lr_schedule: Schedule) -> FedPolicy:
        policy = self.policy_class(
            self.observation_space, self.action_space, lr_schedule, **self.policy_kwargs
        )
        return policy.to(self.device)  # type: ignore[return-value]

    def _make_node_policies(self) -> list[FedPolicy]:
        """theta^R_{n,(0)}: every node starts as a copy of the global policy, with its own optimizer."""
        nodes = []
        for _ in range(self.n_nodes):
            node = self._make_policy(self._node_lr_schedule())
            node.load_state_dict(self.policy.state_dict())
            nodes.append(node)
        return nodes

    def _node_lr_schedule(self) -> Schedule:
        return self.lr_schedule

    def _local_update_enabled(self) -> bool:
        return False

    def _make_local_estimator(self) -> LocalEstimator:
        return self.gpomdp

    def set_env(self, env: Any, force_reset: bool = True) -> None:
        """
        Replace the federation (same number of nodes and spaces), in any form the constructor accepts.

        :param env: The new federation.
        :param force_reset: Passed to SB3's ``set_env``.
        """
        n_nodes = None if is_multi(env) else self.n_nodes
        fed_env = FederatedVecEnv.from_spec(env, n_nodes, self.env_kwargs)
        if fed_env.n_nodes != self.n_nodes:
            raise ValueError(f"env: the model has {self.n_nodes} nodes, the env given {fed_env.n_nodes}")
        super().set_env(fed_env, force_reset)
        self._setup_estimators()
        self.local_estimator.set_envs(self.env, env, n_nodes, self.env_kwargs)

    def set_random_seed(self, seed: int | None = None) -> None:
        """
        Seed the global RNGs as SB3 does, and restart the model's own generator (B, M, env and sampling seeds).

        :param seed: The seed.
        """
        super().set_random_seed(seed)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            if hasattr(self, "local_estimator"):
                self.local_estimator.reseed(seed)

    def use_per_node_seeding(self, seed: int) -> None:
        """
        Seed node n's batch of epoch c from (``seed``, n, c) alone, as ``node_seeding="per_node"`` does
        (:func:`~sb3_fed.seeding.node_sample_seeds`): what a remote federation's nodes can reproduce.

        :param seed: The nodes' seed (>= 0).
        """
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
        self.node_seeding = "per_node"
        self._node_seed = int(seed)

    # --- read-only state ----------------------------------------------------------------------

    @property
    def epoch(self) -> int:
        """The epochs c completed or begun so far (0 before the first)."""
        return self._n_epochs

    @property
    def partition(self) -> np.ndarray:
        """e_n in force for the next (or current) epoch, shape (N,) (a copy)."""
        assert self._partition is not None
        return self._partition.copy()

    @property
    def node_seed(self) -> int | None:
        """The seed of the nodes' batches with ``node_seeding="per_node"`` (None otherwise)."""
        return self._node_seed

    # --- the training loop -------------------------------------------------------------------

    def learn(
        self: SelfFederated,
        total_timesteps: int | None = None,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "FedPG",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
        total_traces: int | None = None,
    ) -> SelfFederated:
        """
        Train for a budget of env steps and/or traces (whichever is reached first), epoch by epoch.

        :param total_timesteps: Budget in env steps (SB3's meaning), or None.
        :param callback: Callback(s) called with the state of the algorithm: SB3 callbacks
            (``on_step`` once per epoch) and :class:`~sb3_fed.callbacks.FedCallback` hooks.
        :param log_interval: Log every ``log_interval`` epochs (None: never).
        :param tb_log_name: The name of the run for TensorBoard logging.
        :param reset_num_timesteps: Whether to reset ``num_timesteps`` and ``num_traces``; with
            False the budgets are added to the current counts, as in SB3.
        :param progress_bar: Display a progress bar (in traces, or env steps when only
            ``total_timesteps`` is given) using tqdm and rich.
        :param total_traces: Budget in traces, local and master (the paper's unit: 30,000).
            With neither budget given, the paper's 30,000 traces are used (and logged).
        :return: the trained model
        """
        callback = self.begin_training(
            total_timesteps, total_traces, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        while self.within_budget():
            self.begin_epoch()
            callback.on_rollout_start()
            local = self.local_round()
            callback.update_locals(self._rollout_locals(local))
            callback.on_rollout_end()
            self.server_update(local)
            if not self.end_epoch(log_interval):
                break
        self.end_training()
        return self

    def begin_training(
        self,
        total_timesteps: int | None = None,
        total_traces: int | None = None,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "FedPG",
        progress_bar: bool = False,
    ) -> BaseCallback:
        """
        Set the budgets, the logger and the callbacks up, as the start of :meth:`learn` does.

        :param total_timesteps: Budget in env steps, or None.
        :param total_traces: Budget in traces, or None (both None: the paper's 30,000 traces).
        :param callback: The callbacks.
        :param reset_num_timesteps: Whether to reset the counters (else the budgets are added to them).
        :param tb_log_name: The name of the run for TensorBoard logging.
        :param progress_bar: Display a progress bar.
        :return: The callback object whose hooks the loop calls.
        """
        budget_note = None
        if total_timesteps is None and total_traces is None:
            total_traces = PAPER_TRACE_BUDGET
            budget_note = (
                f"FedPG.learn(): neither total_timesteps nor total_traces given; running the paper's budget "
                f"of total_traces={PAPER_TRACE_BUDGET} (local and master traces together)"
            )
        if total_timesteps is not None:
            total_timesteps = check_positive_int("total_timesteps", total_timesteps)
        if total_traces is not None:
            total_traces = check_positive_int("total_traces", total_traces)
            if reset_num_timesteps:
                self.num_traces = 0
            else:
                total_traces += self.num_traces
        self._total_traces = total_traces
        steps_budget, callback = self._setup_learn(
            0 if total_timesteps is None else total_timesteps,
            callback,
            reset_num_timesteps,
            tb_log_name,
            progress_bar,
        )
        self._total_timesteps_budget = None if total_timesteps is None else steps_budget
        if reset_num_timesteps and total_traces is None:
            self.num_traces = 0
        if budget_note is not None:
            self.logger.log(budget_note)
        self._callback = callback
        self._stop_requested = False
        self._start_learning()
        callback.on_training_start(
            {"total_timesteps": self._total_timesteps_budget, "total_traces": total_traces}, globals()
        )
        return callback

    def _start_learning(self) -> None:
        self.local_estimator.start_learning()

    def within_budget(self) -> bool:
        """:return: Whether neither budget of the current :meth:`learn` is used up."""
        if self._total_timesteps_budget is not None and self.num_timesteps >= self._total_timesteps_budget:
            return False
        return not (self._total_traces is not None and self.num_traces >= self._total_traces)

    def begin_epoch(self) -> EpochPlan:
        """
        Alg. 1 line 2: c <- c + 1, theta_tilde <- theta^L_(c-1), draw B^(c) ~ U{local_batch}.

        :return: The epoch's plan (what every node needs to know).
        """
        self._n_epochs += 1
        low, high = self.local_batch
        self._epoch_local_batch = int(self._rng.integers(low, high + 1))
        self._snapshot_policy.load_state_dict(self.policy.state_dict())
        self._update_learning_rates()
        self._plan = EpochPlan(
            epoch=self._n_epochs,
            n_traces=self._epoch_local_batch,
            partition=self._partition.copy(),
            local_learning_rate=float(self._node_lr_schedule()(self._current_progress_remaining)),
            progress_remaining=float(self._current_progress_remaining),
        )
        self._epoch_metrics = {}
        return self._plan

    def _update_learning_rates(self) -> None:
        self._update_learning_rate(self.policy.optimizer)

    def _update_learning_rate(self, optimizers: list[th.optim.Optimizer] | th.optim.Optimizer) -> None:
        """SB3's update of the step sizes from the schedule, keeping each group's ``lr_scale``.

        :param optimizers: An optimizer or a list of them.
        """
        rate = self.lr_schedule(self._current_progress_remaining)
        self.logger.record("train/learning_rate", rate)
        for optimizer in optimizers if isinstance(optimizers, list) else [optimizers]:
            update_learning_rate(optimizer, rate)

    def local_round(self) -> LocalRound:
        """
        The nodes' part of the epoch (Alg. 1 lines 4-11) with :attr:`local_estimator`.

        :return: The round's record, to pass to :meth:`server_update`.
        """
        assert self._plan is not None, "call begin_epoch() first"
        tasks = [self._node_task(node) for node in range(self.n_nodes)]
        return self.local_estimator.local_round(tasks, self._plan)

    def _node_task(self, node: int) -> NodeTask:
        """Node n's task: its policy, B copies of its env and its batch's seeds (where the strategy samples)."""
        assert self.env is not None and self._plan is not None
        env, n_traces = self.env, self._plan.n_traces
        if self.node_seeding == "per_node":
            assert self._node_seed is not None
            node_seed, epoch = self._node_seed, self._n_epochs

            def seeds() -> tuple[int, int]:
                return node_sample_seeds(node_seed, node, epoch)
        else:
            seeds = self._draw_seeds
        return self.local_estimator.make_task(
            node,
            int(self._plan.partition[node]),
            self.node_policies[node],
            lambda: env.node_vec_env(node, n_traces),
            seeds,
        )

    def _draw_seeds(self) -> tuple[int, int]:
        env_seed, torch_seed = (int(s) for s in self._rng.integers(0, 2**31 - 1, size=2))
        return env_seed, torch_seed

    def server_update(self, local: LocalRound) -> None:
        """
        The satellite's part of the epoch (Alg. 1 lines 12-20) on the nodes' record.

        :param local: What the nodes reported (:meth:`local_round`, or a remote federation's
            :meth:`~sb3_fed.local_round.LocalRound.from_node_reports`). A node absent from
            ``local.nodes`` takes no part in this epoch.
        """
        raise NotImplementedError

    def end_epoch(self, log_interval: int | None = 1) -> bool:
        """
        Close the epoch: progress, SB3's ``on_step`` (once per epoch), the log.

        :param log_interval: Dump the log every ``log_interval`` epochs (None: never).
        :return: False if a callback asked to stop.
        """
        self._update_current_progress_remaining_budget()
        assert self._callback is not None, "call begin_training() first"
        continue_training = self._callback.on_step() and not self._stop_requested
        if log_interval is not None and self._n_epochs % log_interval == 0:
            self.dump_logs(self._n_epochs)
        return bool(continue_training)

    def end_training(self) -> None:
        """Call the callbacks' ``on_training_end`` and forget them."""
        if self._callback is not None:
            self._callback.on_training_end()
        self._callback = None

    def _update_current_progress_remaining_budget(self) -> None:
        done = 0.0
        if self._total_timesteps_budget is not None:
            done = max(done, self.num_timesteps / self._total_timesteps_budget)
        if self._total_traces is not None:
            done = max(done, self.num_traces / self._total_traces)
        self._current_progress_remaining = 1.0 - min(done, 1.0)

    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        """As SB3's, with :class:`~sb3_fed.callbacks.FedCallbackList` and a progress bar counting traces."""
        if isinstance(callback, list):
            callback = FedCallbackList(callback)
        if callback is not None and not isinstance(callback, BaseCallback):
            callback = ConvertCallback(callback)
        if callback is None:
            callback = FedCallbackList([])
        callback = adapt_progress_bars(callback)  # a user's SB3 ProgressBarCallback counts our budget too
        if progress_bar:
            callback = FedCallbackList([callback, FedProgressBarCallback()])
        callback.init_callback(self)
        return callback

    def _rollout_locals(self, local: LocalRound) -> dict[str, Any]:
        """
        The callback locals of the epoch (SB3's names where they mean the same, see
        :func:`~sb3_fed.callbacks.epoch_locals`), plus ``local_round`` and ``plan``.
        """
        if local.traces is not None:
            names = epoch_locals(local.traces)
        else:  # a learner's episodes (or remote reports): one finished episode per entry
            names = {
                "dones": np.ones(len(local.episodes), dtype=bool),
                "infos": [{"episode": dict(episode)} for episode in local.episodes],
                "n_traces": len(local.episodes),
            }
        return {**names, "local_round": local, "plan": self._plan}

    # --- what the satellite does with a record ------------------------------------------------

    def _receive(self, local: LocalRound) -> LocalRound:
        """
        Count the nodes' traces, buffer their episodes, call ``on_local_gradients`` (which may
        replace the gradients) and check them.

        :return: The record with the gradients the callbacks left.
        """
        assert self.ep_info_buffer is not None
        self.num_traces += local.traces_sampled
        self.num_timesteps += local.steps_sampled
        self.ep_info_buffer.extend(local.episodes[-self._stats_window_size :])
        if self.ep_success_buffer is not None:
            self.ep_success_buffer.extend(
                episode["is_success"] for episode in local.episodes if "is_success" in episode
            )
        nodes = local.nodes
        data = LocalGradientsData(
            epoch=self._n_epochs,
            gradients=local.gradients,
            losses=np.asarray(local.losses),
            total_rewards=np.asarray(local.total_rewards),
            n_traces=local.n_traces,
            partition=self._partition[list(nodes)].copy(),
            parameter_names=list(self._param_names),
        )
        dispatch(self._callback, "on_local_gradients", data)
        for row, node in enumerate(nodes):
            check_finite(
                data.gradients[row],
                f"node {node}, stage 'local gradients after callbacks' (epoch {self._n_epochs})",
            )
        local.gradients, local.losses, local.total_rewards = data.gradients, data.losses, data.total_rewards
        return local

    def _sample_batch(self, vec_env: Any, policy: FedPolicy) -> TraceBatch:
        """A batch with seeds from the model's generator (the master's, IndependentSVRPG's inner steps); counted."""
        traces = self.gpomdp.sample(vec_env, policy, self._draw_seeds())
        self.num_traces += traces.n_traces
        self.num_timesteps += traces.n_steps
        return traces

    def _master_step_hook(self, step: MasterStep) -> None:
        dispatch(self._callback, "on_master_step", step)

    # --- logging --------------------------------------------------------------------------

    def _log_epoch(
        self,
        local: LocalRound,
        decision: PersonalizationResult | None,
        steps: list[MasterStep],
        inner_loop_length: float,
    ) -> None:
        """Record the epoch's metrics and call the ``on_epoch_end`` hook (per-node rows: ``local.nodes``)."""
        nodes = local.nodes
        self._n_updates += len(steps)
        metrics: dict[str, Any] = {}
        metrics["rollout/total_reward"] = float(np.mean(local.total_rewards))
        for node, value in zip(nodes, local.total_rewards):
            metrics[f"rollout/total_reward_node_{node}"] = float(value)
        metrics["train/local_loss"] = float(np.mean(local.losses))
        sampled = [step for step in steps if step.sampled]
        if sampled:
            metrics["train/master_loss"] = float(np.mean([step.loss for step in sampled]))
            metrics["fed/iw_max"] = float(max(step.iw_max for step in sampled))
            metrics["fed/iw_ess"] = float(np.mean([step.iw_ess for step in sampled]))
        metrics["train/n_updates"] = self._n_updates
        if decision is not None:
            metrics["fed/grad_distance_mean"] = decision.mean_distance
            metrics["fed/median_node"] = nodes[decision.median_node]
            for row, node in enumerate(nodes):
                metrics[f"fed/distance_to_median_node_{node}"] = float(decision.distance_to_median[row])
            for node in range(self.n_nodes):
                metrics[f"fed/partition_node_{node}"] = int(decision.partition[node])
            if decision.thresholds is not None:
                metrics["fed/threshold_close"], metrics["fed/threshold_far"] = decision.thresholds
        metrics["fed/grad_norm_mean"] = float(local.gradients.norm(dim=1).mean())
        metrics["fed/inner_loop_length"] = float(inner_loop_length)
        metrics["time/epochs"] = self._n_epochs
        for key, value in metrics.items():
            self.logger.record(key, value)
        self._epoch_metrics = metrics
        data = EpochData(self._n_epochs, metrics, self.num_traces, self.num_timesteps)
        if not dispatch(self._callback, "on_epoch_end", data):
            self._stop_requested = True

    def dump_logs(self, iteration: int = 0) -> None:
        """Write the log: the epoch's metrics, ``time/traces`` and SB3's time and rollout keys."""
        self.logger.record("time/traces", self.num_traces)
        super().dump_logs(iteration)

    # --- prediction ---------------------------------------------------------------------------

    def _check_node(self, node: Any) -> int:
        if isinstance(node, bool) or not isinstance(node, int | np.integer) or not 0 <= node < self.n_nodes:
            raise ValueError(f"node must be an integer in [0, {self.n_nodes - 1}], got {node!r}")
        return int(node)

    def get_node_policy(self, node: int) -> FedPolicy:
        """
        :param node: Node index in [0, N - 1].
        :return: Node n's policy.
        """
        return self.node_policies[self._check_node(node)]

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
        node: int | None = None,
    ) -> tuple[Any, tuple[np.ndarray, ...] | None]:
        """
        Get the action of the global policy (``node=None``) or of node n's policy.

        :param observation: the input observation
        :param state: The last hidden states (unused; returned as is)
        :param episode_start: The last masks (unused)
        :param deterministic: Whether or not to return deterministic actions.
        :param node: None for the global policy (``model.policy``), else a node index.
        :return: the model's action and the next hidden state (hybrid actions as the env's dict)
        """
        policy = self.policy if node is None else self.get_node_policy(node)
        return policy.predict(observation, state, episode_start, deterministic)

    # --- save / load ----------------------------------------------------------------------

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "_snapshot_policy",
            "_callback",
            "_master",
            "_layer_groups",
            "_param_layer",
            "_param_names",
            "_local_lr_schedule",
            "_local_learners",
            "gpomdp",
            "local_estimator",
            "_plan",
            "_epoch_metrics",
            "_faults",
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts = ["policy", "policy.optimizer", "node_policies"]
        state_dicts += [f"node_policies.{node}.optimizer" for node in range(len(self.node_policies))]
        return state_dicts, []

    @classmethod
    def _federation_for_load(cls, env: Any, data: dict[str, Any]) -> FederatedVecEnv:
        n_nodes = data.get("n_nodes")
        fed_env = FederatedVecEnv.from_spec(env, None if is_multi(env) else n_nodes, data.get("env_kwargs"))
        if fed_env.n_nodes != n_nodes:
            raise ValueError(f"env: the saved model has {n_nodes} nodes, the env given {fed_env.n_nodes}")
        return fed_env

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfFederated],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: Any = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfFederated:
        """
        Load a model saved with ``save()``: global policy, every node's parameters, every optimizer,
        the partition, the counters and the random generator.

        :param path: path to the file (or a file-like) where to load the agent from
        :param env: The federation to continue on, in any form the constructor accepts (for a
            single env id / env / factory, the saved ``n_nodes`` is used), or None for prediction only.
        :param device: Device on which the code should run.
        :param custom_objects: Dictionary of objects to replace upon loading (see SB3).
        :param print_system_info: Whether to print system info from the saved model.
        :param force_reset: Kept for SB3's signature (the nodes reset their envs for every batch anyway).
        :param kwargs: extra arguments to change the model when loading
        :return: new model instance with loaded parameters
        """
        if env is not None and not isinstance(env, FederatedVecEnv):
            data, _, _ = load_from_zip_file(path, device=device, custom_objects=custom_objects)
            if isinstance(path, io.BufferedIOBase):
                path.seek(0)
            assert data is not None
            env = cls._federation_for_load(env, data)
        return super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)
