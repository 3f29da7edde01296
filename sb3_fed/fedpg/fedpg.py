"""FedPG: federated policy gradient with adaptive personalisation (paper Sec. IV, Algorithms 1 and 2).

One epoch c of :meth:`FederatedPolicyGradient.learn` is one pass of Algorithm 1:

====================================  =========================================  ==========================
Algorithm 1                           method                                     module
====================================  =========================================  ==========================
line 2   theta_tilde <- theta^L       :meth:`~FederatedPolicyGradient._begin_epoch`
lines 4-8  layer-wise composition     :meth:`~FederatedPolicyGradient._compose`  :mod:`sb3_fed.personalization`
lines 9-10 sample B traces per node   :meth:`~FederatedPolicyGradient._sample_local`  :mod:`sb3_fed.rollout`
line 11  mu_n, Eq. (localG)           :meth:`~FederatedPolicyGradient._local_gradients`  :mod:`sb3_fed.estimators`
(Sec. IV.A) local layers updated      :meth:`~FederatedPolicyGradient._local_update`
line 12  Delta e_n, Alg. 2            :meth:`~FederatedPolicyGradient._personalize`  :mod:`sb3_fed.personalization`
line 13  mu = mean_n mu_n             :meth:`~FederatedPolicyGradient._aggregate`  :mod:`sb3_fed.aggregation`
lines 14-20 SVRPG inner loop          :meth:`~FederatedPolicyGradient._master_inner_loop`  :mod:`sb3_fed.master`
====================================  =========================================  ==========================

:meth:`collect_rollouts` runs lines 2-10 and :meth:`train` lines 11-20, where SB3's on-policy
algorithms have them. With ``local_learner=PPO`` (any SB3 ``OnPolicyAlgorithm``), lines 9-11 are
each node's own ``collect_rollouts`` + ``train`` and mu_n its parameter change
(:mod:`sb3_fed.local_learners`).

Logger keys (SB3 logger, so stdout / CSV / TensorBoard work; one row per epoch; these names are stable):

==================================  ====================================================================
``rollout/total_reward``            mean over nodes of the mean total reward sum_t r_n[t] of the local traces
``rollout/total_reward_node_{n}``   the same for node n
``rollout/ep_rew_mean``, ``ep_len_mean``  SB3's: over the last ``stats_window_size`` local traces
``train/local_loss``                mean over nodes of the local GPOMDP surrogate loss
``train/master_loss``               mean surrogate loss of the master's sampled inner steps (if any)
``train/learning_rate``, ``train/n_updates``  SB3's (n_updates counts global updates)
``fed/grad_distance_mean``          mean of ||mu_n - mu_n'|| over the pairs n < n' (Alg. 2)
``fed/distance_to_median_node_{n}`` d_{n, n_bar}
``fed/median_node``                 n_bar
``fed/partition_node_{n}``          e_n decided this epoch (used by the next one)
``fed/threshold_close``, ``fed/threshold_far``  thresholds in distance units (scaled in relative mode)
``fed/grad_norm_mean``              mean ||mu_n||, the scale to compare the thresholds with
``fed/inner_loop_length``           M (IndependentSVRPG: mean M_n)
``fed/iw_max``                      largest importance weight of the epoch's inner steps (after truncation)
``fed/iw_ess``                      mean effective sample size (out of b) of those steps
``time/traces``                     ``num_traces``: traces sampled so far, local and master
``time/epochs``                     epochs c so far
``time/fps``, ``time/time_elapsed``, ``time/total_timesteps``, ``time/iterations``  SB3's
==================================  ====================================================================

The per-inner-step values (importance weights, ESS, kappa's norm) go to the ``on_master_step``
hook of a :class:`~sb3_fed.callbacks.FedCallback`.
"""

from __future__ import annotations

import copy
import io
import pathlib
import warnings
from collections.abc import Callable, Sequence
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
from stable_baselines3.common.utils import FloatSchedule, update_learning_rate
from torch import nn

from sb3_fed.aggregation import AggregationStrategy, make_aggregation
from sb3_fed.callbacks import (
    AggregationData,
    EpochData,
    FedCallbackList,
    FedProgressBarCallback,
    LocalGradientsData,
    dispatch,
)
from sb3_fed.estimators import (
    IW_MODES,
    check_finite,
    flat_grad,
    gpomdp_surrogate,
    gpomdp_weights,
    set_flat_grad,
)
from sb3_fed.fedpg.policies import FedPolicy, policy_aliases
from sb3_fed.local_learners import (
    LocalLearners,
    attach_node_envs,
    check_local_learner,
    complete_policy_kwargs,
    master_fallback,
    resolve_learner_policy,
)
from sb3_fed.master import INNER_LOOP_CONVENTIONS, MasterStep, SVRPGMaster
from sb3_fed.personalization import (
    PersonalizationResult,
    PersonalizationStrategy,
    compose_,
    layer_index,
    make_personalization,
)
from sb3_fed.rollout import FederatedVecEnv, TraceBatch, policy_log_probs, sample_traces
from sb3_fed.seeding import NODE_SEEDINGS, node_sample_seeds

SelfFedPG = TypeVar("SelfFedPG", bound="FederatedPolicyGradient")

#: The paper's training budget (Sec. V.A): 3 x 10^4 experience traces, local and master together.
PAPER_TRACE_BUDGET = 30_000
MASTERS = ("svrpg", None)


def _positive_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _check_local_batch(local_batch: Any) -> tuple[int, int]:
    if isinstance(local_batch, int | np.integer) and not isinstance(local_batch, bool):
        low = high = local_batch
    else:
        try:
            low, high = local_batch
        except (TypeError, ValueError):
            raise ValueError(
                f"local_batch must be an int or a pair (low, high), got {local_batch!r}"
            ) from None
    for value in (low, high):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
            raise ValueError(f"local_batch must hold positive integers, got {local_batch!r}")
    if low > high:
        raise ValueError(f"local_batch must satisfy low <= high, got {local_batch!r}")
    return int(low), int(high)


def _is_multi(env: Any) -> bool:
    """Whether ``env`` already says how many nodes there are (a list, a federation)."""
    return isinstance(env, list | tuple | FederatedVecEnv) or hasattr(env, "make_vec_env")


def _check_rate(value: Any, name: str) -> None:
    if callable(value):
        return
    if isinstance(value, bool) or not isinstance(value, float | int) or not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive float or a schedule (callable), got {value!r}")


class FederatedPolicyGradient(OnPolicyAlgorithm):
    """
    Federated Policy Gradient with Adaptive Personalization (FedPG-AP), and its variants.

    Paper: "Adaptive Personalized Federated Reinforcement Learning for RIS-Assisted Aerial
    Relays in SAGINs with Fluid Antennas", Sec. IV (Algorithms 1 and 2). N local nodes sample B
    traces each with their personalised policy, estimate GPOMDP gradients mu_n, decide how many
    input-side layers each node keeps for itself (adaptive personalisation), and a master
    refines the global policy with SVRPG (Papini et al., 2018, https://arxiv.org/abs/1806.05618)
    on traces from a virtual environment, using mu = mean_n mu_n as the reference gradient.

    ``personalization="adaptive"`` is FedPG-AP, ``"fixed"`` FedPG-FP, ``"none"`` FedPG-NP; the
    non-federated SVRPG baseline is :class:`IndependentSVRPG`. Works on any Gymnasium env with
    Box, Discrete, MultiDiscrete, MultiBinary or the hybrid flight/RIS Dict action.

    Conventions the paper leaves open (see also DESIGN.md, sec. 4.2):

    - Gradient *ascent* on J. The paper's g is a loss gradient, so mu_n, kappa_m and v_m are
      loss gradients here too and every update is an optimizer step on them (Adam by default).
    - B^(c) ~ U{local_batch} is drawn once per epoch and used by every node (the paper's
      single B^(c)); it also sets the inner-loop length M ~ Geom(B / (B + b)).
    - Nodes start as copies of the global policy. With ``local_update=True`` (default, the
      paper's text) each node applies its own mu_n to its local layers z < e_n (the partition
      in force while it sampled), with its own optimizer, right after computing mu_n;
      ``local_update=False`` is Algorithm 1 literally (local layers only change when inherited).
    - The partition decided in epoch c (Alg. 2) is used for the composition of epoch c + 1.
    - One call of the SB3 callbacks' ``on_step`` per epoch, after the global update.
    - ``num_timesteps`` counts the env steps of every trace (padding excluded), ``num_traces``
      the traces, local and master. ``learn(total_traces=...)`` stops on the latter.
    - Randomness: one ``numpy`` generator seeded with ``seed`` draws, in a fixed order, B, the
      reset seed and a torch seed of every sampled batch, and M; sampling runs under
      ``torch.random.fork_rng`` seeded with that torch seed. The generator is saved, so a run is
      repeatable bit for bit on CPU and ``load()`` then ``learn(reset_num_timesteps=False)``
      continues exactly. ``node_seeding="per_node"`` seeds node n's batch of epoch c from
      (seed, n, c) alone (:func:`sb3_fed.seeding.node_sample_seeds`), as a real federation must
      (Flower, :mod:`sb3_fed.distributed.flower`); B, M and the master's batches stay on the generator.
    - Threads: ``torch.set_num_threads`` is left to the user. With small networks and a busy or
      small machine, ``th.set_num_threads(1)`` is much faster (measured: 2.2 s instead of 48 s
      for the same CartPole run on a loaded 2-core machine); larger networks on an idle machine
      may gain from more threads. Bit-exact comparisons should use the same thread count.

    :param policy: The policy model to use: ``"HybridMlpPolicy"`` (the SAGIN hybrid action),
        ``"MlpPolicy"`` (any supported action space) or a :class:`~sb3_fed.fedpg.policies.FedPolicy` subclass.
    :param env: The federation: a ``sagin_envs.make_federation(...)`` result (nodes and the
        master's virtual env), a list of Gymnasium env ids, envs or env factories (one per node),
        or a single env id / env / factory together with ``n_nodes``. Without a virtual env the
        master samples its batches from the node envs in turn.
    :param personalization: ``"adaptive"`` (FedPG-AP, Alg. 2), ``"fixed"`` (FedPG-FP, e_n = e0),
        ``"none"`` (FedPG-NP, e_n = 0) or a :class:`~sb3_fed.personalization.PersonalizationStrategy`.
    :param e0: Initial partition: nodes keep their own parameters for layers z < e_n,
        e_n = clip(e0 + Delta e_n, 0, Z - 1); must be in [0, Z - 1] (Z = number of hidden layers + 1).
    :param thresholds: (sigma_close, sigma_far) of Alg. 2, 0 <= sigma_close < sigma_far (paper: (2.5, 3.0)).
        Distances scale with the network and the reward normalisation: at the paper's network on
        SAGIN-Hotspot-v0 ||mu_n|| is about 35-90 and d_{n,n'} about 50-130, so (2.5, 3.0) sends
        every node but the median one to e0 - 1 each epoch (see ``fed/grad_norm_mean``).
    :param threshold_mode: ``"absolute"`` (paper) or ``"relative"``: thresholds are multiples of
        the epoch's median pairwise gradient distance (scale-free). Measured at the paper's setting,
        d_{n, n_bar} / median d lies in [0.85, 1.04] for 90 % of the non-median nodes, so e.g.
        ``thresholds=(0.9, 1.0)`` splits them into close / buffer / far.
    :param local_batch: B: traces per node per epoch, drawn uniformly from the integers
        [low, high] (paper: (60, 70)); an int gives a fixed B.
    :param master_batch: b: traces per master inner step (paper: 32).
    :param master: ``"svrpg"`` (paper) or None: no master sampling, the global policy takes one
        optimizer step along mu per epoch (federated averaging of gradients).
    :param learning_rate: Step size eta of the master (Adam by default), float or schedule.
    :param local_learning_rate: Step size of the nodes' local updates (default: ``learning_rate``).
    :param gamma: Discount factor of the reward-to-go (not given in the paper; 0.99).
    :param normalize_advantage: Normalise the reward-to-go per trajectory (paper's advantage).
    :param advantage_eps: Added to the std in that normalisation.
    :param local_update: Whether nodes update their local layers with mu_n (see above).
    :param iw: Importance weights of Eq. (IW): ``"trajectory"`` (paper) or ``"per_step"``
        (FedPG-BR: prefix ratio for the term of each step).
    :param iw_clip: Truncation of the importance weights, w <- min(w, iw_clip) (log-weight capped
        at log(iw_clip)); None: no truncation (weights still capped at e^80 to stay finite).
        Not given in the paper; 10 by default.
    :param inner_loop: Inner-loop length convention: ``"scsg"`` (P(M = k) = (1 - p) p^k, k >= 0,
        p = B / (B + b), mean B / b) or ``"fedpg_br"`` (numpy's geometric with b / (B + b), mean 1 + B / b).
    :param aggregation: ``"mean"`` (paper) or an :class:`~sb3_fed.aggregation.AggregationStrategy`.
    :param node_seeding: ``"sequential"`` (default): the seeds of every batch come from the model's
        generator in a fixed order; ``"per_node"``: node n's batch of epoch c is seeded from
        (seed, n, c) alone, the scheme of the Flower federation, which then matches this model exactly.
        Native estimator only (local learners seed their own nodes).
    :param local_learner: None (the native GPOMDP estimator) or an SB3 ``OnPolicyAlgorithm`` subclass
        (PPO, A2C, sb3-contrib's TRPO, your own): each node then trains an instance of it on its env,
        one rollout (its ``n_steps``) and one ``train()`` per epoch, and its parameter change
        theta_before - theta_after is the node's mu_n (see :mod:`sb3_fed.local_learners`). ``policy``
        is then the learners' policy (``"MlpPolicy"`` is the learner's; ``"HybridMlpPolicy"`` is
        :class:`~sb3_fed.common.hybrid_policy.HybridActorCriticPolicy` on ``FlattenHybridAction``
        nodes) and ``policy_kwargs`` its arguments. The SVRPG master needs a FedPolicy: with any other
        policy class it falls back to ``master=None`` with a warning. ``local_batch``,
        ``local_learning_rate``, ``gamma``, ``normalize_advantage``, ``advantage_eps`` and
        ``max_episode_steps`` do not apply to the nodes then (the learner has its own).
    :param local_learner_kwargs: Keyword arguments of the local learner (``n_steps``, ``learning_rate``,
        ``batch_size``...); ``policy``, ``policy_kwargs``, ``seed``, ``device``, ``verbose`` and
        ``tensorboard_log`` are FedPG's.
    :param local_learner_n_envs: With a local learner: copies of its node's env each learner steps
        at once, so one rollout holds ``n_steps`` x ``local_learner_n_envs`` steps (SB3's ``n_envs``).
        A federation's copies are natively batched (``SAGINVectorEnv``, one numpy step for all, see
        :class:`~sb3_fed.common.vec_env.BatchedVecEnv`); other node envs go in a ``DummyVecEnv``.
    :param server_learning_rate: With a local learner: step size of the global update
        theta <- theta - eta_s mu (plain SGD), float or schedule; default 1.0, which makes the shared
        layers the mean of the nodes' trained layers (FedAvg).
    :param layer_map: With a local learner: which parameters form the layers z = 0..Z-1, as a list of
        Z lists of parameter names or module prefixes, or a callable ``policy -> list``; parameters
        named by none stay local (never aggregated). Default: hidden layers of the policy net, then
        the action head; the value net local (:func:`~sb3_fed.local_learners.actor_critic_layer_map`).
    :param n_nodes: Number of nodes when ``env`` is a single env id / env / factory.
    :param env_kwargs: Keyword arguments of ``gym.make`` / ``gym.make_vec`` when nodes are env ids.
    :param max_episode_steps: Cap on a trace's length (default: the env spec's, else 100,000).
    :param stats_window_size: Window size for ``rollout/ep_rew_mean`` and ``rollout/ep_len_mean``
        (over the most recent local traces).
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param monitor_wrapper: Wrap the master's single env (``model.env``) in a ``Monitor``.
    :param policy_kwargs: additional arguments to be passed to the policy on creation, e.g.
        ``dict(net_arch=[1024, 512, 256], activation_fn=nn.Tanh)`` (the paper's, the default).
    :param verbose: Verbosity level: 0 for no output, 1 for info messages (such as device or wrappers used), 2 for
        debug messages
    :param seed: Seed for the pseudo random generators
    :param device: Device (cpu, cuda, ...) on which the code should be run.
        Setting it to auto, the code will be run on the GPU if possible.
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = policy_aliases
    policy: FedPolicy
    env: FederatedVecEnv | None

    def __init__(
        self,
        policy: str | type[FedPolicy],
        env: Any,
        personalization: str | PersonalizationStrategy = "adaptive",
        e0: int = 1,
        thresholds: tuple[float, float] = (2.5, 3.0),
        threshold_mode: str = "absolute",
        local_batch: int | tuple[int, int] = (60, 70),
        master_batch: int = 32,
        master: str | None = "svrpg",
        learning_rate: float | Schedule = 1e-3,
        local_learning_rate: float | Schedule | None = None,
        gamma: float = 0.99,
        normalize_advantage: bool = True,
        advantage_eps: float = 1e-8,
        local_update: bool = True,
        iw: str = "trajectory",
        iw_clip: float | None = 10.0,
        inner_loop: str = "scsg",
        aggregation: str | AggregationStrategy = "mean",
        node_seeding: str = "sequential",
        local_learner: type[OnPolicyAlgorithm] | None = None,
        local_learner_kwargs: dict[str, Any] | None = None,
        local_learner_n_envs: int = 1,
        server_learning_rate: float | Schedule | None = None,
        layer_map: Any = None,
        n_nodes: int | None = None,
        env_kwargs: dict[str, Any] | None = None,
        max_episode_steps: int | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        monitor_wrapper: bool = True,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        # Validate everything first, so a bad argument fails before any env is built.
        personalization_strategy = make_personalization(personalization, e0, thresholds, threshold_mode)
        aggregation_strategy = make_aggregation(aggregation)
        local_batch = _check_local_batch(local_batch)
        master_batch = _positive_int(master_batch, "master_batch")
        if master not in MASTERS:
            raise ValueError(f"master must be one of {MASTERS}, got {master!r}")
        _check_rate(learning_rate, "learning_rate")
        if local_learning_rate is not None:
            _check_rate(local_learning_rate, "local_learning_rate")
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
        if node_seeding != "sequential" and local_learner is not None:
            raise ValueError(
                "node_seeding='per_node' applies to the native estimator only: local learners seed their own nodes"
            )
        if max_episode_steps is not None:
            max_episode_steps = _positive_int(max_episode_steps, "max_episode_steps")
        if n_nodes is not None:
            n_nodes = _positive_int(n_nodes, "n_nodes")
        if threshold_mode == "relative" and tuple(thresholds) == (2.5, 3.0):
            warnings.warn(
                "threshold_mode='relative' with the paper's absolute thresholds (2.5, 3.0): every node is then "
                "'close' (2.5 x the median distance). Pass relative thresholds, e.g. thresholds=(0.9, 1.0).",
                UserWarning,
                stacklevel=2,
            )
        if local_learner is None:
            for name, value in [("local_learner_kwargs", local_learner_kwargs), ("layer_map", layer_map)]:
                if value is not None:
                    raise ValueError(f"{name} applies to local learners only: pass local_learner=... too")
            if local_learner_n_envs != 1:
                raise ValueError(
                    "local_learner_n_envs applies to local learners only: pass local_learner=... too"
                )
            if server_learning_rate is not None:
                raise ValueError(
                    "server_learning_rate applies to local learners only (native FedPG: learning_rate)"
                )
        else:
            local_learner_kwargs = check_local_learner(local_learner, local_learner_kwargs)
            local_learner_n_envs = _positive_int(local_learner_n_envs, "local_learner_n_envs")
            server_learning_rate = 1.0 if server_learning_rate is None else server_learning_rate
            _check_rate(server_learning_rate, "server_learning_rate")
            policy = resolve_learner_policy(local_learner, policy)
            master = master_fallback(master, policy, local_learner)

        fed_env = None
        if env is not None:
            fed_env = FederatedVecEnv.from_spec(env, n_nodes, env_kwargs, monitor_wrapper)
            if local_learner is not None:
                attach_node_envs(fed_env, env, n_nodes, env_kwargs)
                policy_kwargs = complete_policy_kwargs(policy, policy_kwargs, fed_env)

        super().__init__(
            policy,
            fed_env,  # type: ignore[arg-type]
            learning_rate=learning_rate,
            n_steps=1,  # unused: FedPG samples whole traces, B per node and epoch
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

        self.personalization = personalization
        self.e0 = e0
        self.thresholds = tuple(thresholds)
        self.threshold_mode = threshold_mode
        self.local_batch = local_batch
        self.master_batch = master_batch
        self.master = master
        self.local_learning_rate = local_learning_rate
        self.normalize_advantage = normalize_advantage
        self.advantage_eps = float(advantage_eps)
        self.local_update = local_update
        self.iw = iw
        self.iw_clip = iw_clip
        self.inner_loop = inner_loop
        self.aggregation = aggregation
        self.node_seeding = node_seeding
        self.local_learner = local_learner
        self.local_learner_kwargs = local_learner_kwargs
        self.local_learner_n_envs = local_learner_n_envs
        self.server_learning_rate = server_learning_rate
        self.layer_map = layer_map
        self.env_kwargs = env_kwargs
        self.max_episode_steps = max_episode_steps
        self.n_nodes = fed_env.n_nodes if fed_env is not None else n_nodes
        self.personalization_strategy = personalization_strategy
        self.aggregation_strategy = aggregation_strategy

        # Training state (saved with the model; _setup_model keeps what load() restored).
        self.num_traces = 0
        self._n_epochs = 0
        self._partition: np.ndarray | None = None
        self._rng: np.random.Generator | None = None
        self._node_seed: int | None = None
        self._master_batches = 0
        self._epoch_local_batch = 0
        self._callback: BaseCallback | None = None
        self._local_traces: list[TraceBatch] = []
        self._stop_requested = False
        self._local_learners: LocalLearners | None = None
        self._local_learner_state: dict[str, Any] | None = None

        if _init_setup_model:
            self._setup_model()

    # --- construction ---------------------------------------------------------------------

    def _setup_model(self) -> None:
        """Create the global policy, the nodes' policies and optimizers, the snapshot and the partition."""
        # (JSON turns the tuples into lists on save)
        self.thresholds = tuple(self.thresholds)
        self.local_batch = tuple(self.local_batch)
        self._setup_lr_schedule()
        local_rate = self.learning_rate if self.local_learning_rate is None else self.local_learning_rate
        self._local_lr_schedule = FloatSchedule(local_rate)
        BaseAlgorithm.set_random_seed(self, self.seed)
        if self._rng is None:
            self._rng = np.random.default_rng(self.seed)
        if self.node_seeding == "per_node" and self._node_seed is None:
            self._node_seed = int(self._rng.integers(0, 2**31 - 1)) if self.seed is None else int(self.seed)
        if self.n_nodes is None:
            raise ValueError("n_nodes: cannot build a FedPG model without an env or n_nodes")

        if self.local_learner is not None:
            self._setup_local_learners()
        else:
            self.policy = self._make_policy(self.lr_schedule)
            if not hasattr(self.policy, "layer_groups"):
                raise ValueError(
                    f"policy: {self.policy_class.__name__} has no layer_groups(); FedPG needs a FedPolicy (sb3_fed.fedpg.policies)"
                )
            self._layer_groups = self.policy.layer_groups()
            self._n_layers = len(self._layer_groups)
            self._param_layer = layer_index(self.policy, self._layer_groups)
            self._param_names = [name for name, _ in self.policy.named_parameters()]
            self.node_policies = nn.ModuleList(self._make_node_policies())
            self._snapshot_policy = self._make_policy(self.lr_schedule)
        self._snapshot_policy.set_training_mode(False)

        self.personalization_strategy.setup(self.n_nodes, self._n_layers)
        if self._partition is None:
            self._partition = self.personalization_strategy.initial_partition()
        self._master = SVRPGMaster(
            gamma=self.gamma,
            normalize_advantage=self.normalize_advantage,
            advantage_eps=self.advantage_eps,
            iw=self.iw,
            iw_clip=self.iw_clip,
            inner_loop=self.inner_loop,
        )

    def _setup_local_learners(self) -> None:
        """With ``local_learner``: one learner per node; the global model has the learners' architecture."""
        self.lr_schedule = FloatSchedule(self.server_learning_rate)
        self._local_learners = LocalLearners(
            self.local_learner,
            self.local_learner_kwargs,
            self.policy_class,
            self.policy_kwargs,
            self.n_nodes,
            self.observation_space,
            self.action_space,
            getattr(self.env, "node_env_fns", None),
            self.seed,
            self.device,
            self.layer_map,
            self._local_learner_state,
            lambda: self.logger,
            getattr(self.env, "node_vec_env_fns", None),
            getattr(self, "local_learner_n_envs", 1),  # models saved before the argument have 1
        )
        self._local_learner_state = self._local_learners.state
        self.policy = self._local_learners.make_global_policy(self.lr_schedule(1))
        layer_map = self._local_learners.layer_map
        self._layer_groups = layer_map.groups
        self._n_layers = layer_map.n_layers
        self._param_names = layer_map.federated
        self.node_policies = nn.ModuleList(self._local_learners.policies)
        self._snapshot_policy = copy.deepcopy(self.policy)

    def _make_policy(self, lr_schedule: Schedule) -> FedPolicy:
        policy = self.policy_class(
            self.observation_space, self.action_space, lr_schedule, **self.policy_kwargs
        )
        return policy.to(self.device)  # type: ignore[return-value]

    def _make_node_policies(self) -> list[FedPolicy]:
        """theta^R_{n,(0)}: every node starts as a copy of the global policy, with its own optimizer."""
        nodes = []
        for _ in range(self.n_nodes):
            node = self._make_policy(self._local_lr_schedule)
            node.load_state_dict(self.policy.state_dict())
            nodes.append(node)
        return nodes

    def set_env(self, env: Any, force_reset: bool = True) -> None:
        """
        Replace the federation (same number of nodes and spaces), in any form the constructor accepts.

        :param env: The new federation.
        :param force_reset: Passed to SB3's ``set_env``.
        """
        n_nodes = None if _is_multi(env) else self.n_nodes
        fed_env = FederatedVecEnv.from_spec(env, n_nodes, self.env_kwargs)
        if fed_env.n_nodes != self.n_nodes:
            raise ValueError(f"env: the model has {self.n_nodes} nodes, the env given {fed_env.n_nodes}")
        super().set_env(fed_env, force_reset)
        if self._local_learners is not None:
            attach_node_envs(fed_env, env, n_nodes, self.env_kwargs)
            self._local_learners.set_envs(
                getattr(fed_env, "node_env_fns", None), getattr(fed_env, "node_vec_env_fns", None)
            )

    def set_random_seed(self, seed: int | None = None) -> None:
        """
        Seed the global RNGs as SB3 does, and restart the model's own generator (B, M, env and sampling seeds)
        and, with local learners, every node's.

        :param seed: The seed.
        """
        super().set_random_seed(seed)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            if self._local_learners is not None:
                self._local_learners.reseed(seed)

    # --- the training loop -------------------------------------------------------------------

    def learn(
        self: SelfFedPG,
        total_timesteps: int | None = None,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "FedPG",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
        total_traces: int | None = None,
    ) -> SelfFedPG:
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
        budget_note = None
        if total_timesteps is None and total_traces is None:
            total_traces = PAPER_TRACE_BUDGET
            budget_note = (
                f"FedPG.learn(): neither total_timesteps nor total_traces given; running the paper's budget "
                f"of total_traces={PAPER_TRACE_BUDGET} (local and master traces together)"
            )
        if total_timesteps is not None:
            total_timesteps = _positive_int(total_timesteps, "total_timesteps")
        if total_traces is not None:
            total_traces = _positive_int(total_traces, "total_traces")
            if reset_num_timesteps:
                self.num_traces = 0
            else:
                total_traces += self.num_traces

        steps_budget, callback = self._setup_learn(
            0 if total_timesteps is None else total_timesteps,
            callback,
            reset_num_timesteps,
            tb_log_name,
            progress_bar,
        )
        total_timesteps = None if total_timesteps is None else steps_budget
        if reset_num_timesteps and total_traces is None:
            self.num_traces = 0
        self._total_traces = total_traces
        if budget_note is not None:
            self.logger.log(budget_note)
        self._callback = callback
        self._stop_requested = False
        iteration = 0
        if self._local_learners is not None:
            self._local_learners.start_learning()  # seeded env resets: load() then learn() continues exactly

        callback.on_training_start(locals(), globals())
        assert self.env is not None

        while self._within_budget(total_timesteps, total_traces):
            continue_training = self.collect_rollouts(self.env, callback)
            if not continue_training:
                break
            self.train()
            iteration += 1
            self._update_current_progress_remaining_budget(total_timesteps, total_traces)
            callback.update_locals(locals())
            continue_training = callback.on_step() and not self._stop_requested
            if log_interval is not None and iteration % log_interval == 0:
                self.dump_logs(iteration)
            if not continue_training:
                break

        callback.on_training_end()
        self._callback = None
        return self

    def _within_budget(self, total_timesteps: int | None, total_traces: int | None) -> bool:
        if total_timesteps is not None and self.num_timesteps >= total_timesteps:
            return False
        return not (total_traces is not None and self.num_traces >= total_traces)

    def _update_current_progress_remaining_budget(
        self, total_timesteps: int | None, total_traces: int | None
    ) -> None:
        done = 0.0
        if total_timesteps is not None:
            done = max(done, self.num_timesteps / total_timesteps)
        if total_traces is not None:
            done = max(done, self.num_traces / total_traces)
        self._current_progress_remaining = 1.0 - min(done, 1.0)

    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        """As SB3's, with :class:`~sb3_fed.callbacks.FedCallbackList` and a progress bar counting traces."""
        if isinstance(callback, list):
            callback = FedCallbackList(callback)
        if callback is not None and not isinstance(callback, BaseCallback):
            callback = ConvertCallback(callback)
        if callback is None:
            callback = FedCallbackList([])
        if progress_bar:
            callback = FedCallbackList([callback, FedProgressBarCallback()])
        callback.init_callback(self)
        return callback

    # --- Algorithm 1, lines 2-10: compose and sample --------------------------------------------

    def collect_rollouts(self, env: FederatedVecEnv, callback: BaseCallback) -> bool:  # type: ignore[override]
        """
        Start epoch c and sample B traces at every node with its personalised policy (Alg. 1 lines 2-10).

        :param env: The federation (``self.env``).
        :param callback: Callback; ``on_rollout_start`` / ``on_rollout_end`` bracket the sampling.
        :return: True (kept for SB3's signature: False would abort training).
        """
        self._begin_epoch()
        callback.on_rollout_start()
        if self._local_learners is not None:
            self._collect_learner_rollouts()
        else:
            traces = []
            for node in range(self.n_nodes):
                self._compose(node)
                traces.append(self._sample_local(env, node, self._epoch_local_batch))
            self._local_traces = traces
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def _begin_epoch(self) -> None:
        """Alg. 1 line 2: theta_tilde <- theta^L_(c-1); draw B^(c) ~ U{local_batch}."""
        self._n_epochs += 1
        low, high = self.local_batch
        self._epoch_local_batch = int(self._rng.integers(low, high + 1))
        self._snapshot_policy.load_state_dict(self.policy.state_dict())

    def _compose(self, node: int) -> None:
        """Alg. 1 lines 4-8: theta^R_n[z] keeps the node's own values for z < e_n, the global ones otherwise."""
        compose_(self.node_policies[node], self.policy, self._layer_groups, int(self._partition[node]))

    def _sample_local(self, env: FederatedVecEnv, node: int, n_traces: int) -> TraceBatch:
        """Alg. 1 lines 9-10: tau_{n,i} ~ p(. | theta^R_n), i = 1..B."""
        seeds = None
        if self.node_seeding == "per_node":
            assert self._node_seed is not None
            seeds = node_sample_seeds(self._node_seed, node, self._n_epochs)
        traces = self._sample(env.node_vec_env(node, n_traces), self.node_policies[node], seeds)
        self._update_trace_info(traces)
        return traces

    def _sample(self, vec_env: Any, policy: FedPolicy, seeds: tuple[int, int] | None = None) -> TraceBatch:
        """Sample a batch with ``seeds`` (env, torch) or seeds drawn from the model's generator; count it."""
        if seeds is None:
            seeds = tuple(int(s) for s in self._rng.integers(0, 2**31 - 1, size=2))  # type: ignore[assignment]
        env_seed, torch_seed = seeds
        devices = [self.device] if self.device.type == "cuda" else []
        with th.random.fork_rng(devices=devices):
            th.manual_seed(torch_seed)
            traces = sample_traces(
                vec_env, policy, seed=env_seed, max_steps=self.max_episode_steps, device=self.device
            )
        self.num_traces += traces.n_traces
        self.num_timesteps += traces.n_steps
        return traces

    def _collect_learner_rollouts(self) -> None:
        """With ``local_learner``: compose each node's policy, then run its learner's ``collect_rollouts``."""
        assert self._local_learners is not None and self.ep_info_buffer is not None
        rewards, episodes = [], []
        for node in range(self.n_nodes):
            self._compose(node)
            stats = self._local_learners.collect(node, self._current_progress_remaining)
            self.num_timesteps += stats.n_steps
            self.num_traces += len(stats.episodes)
            self.ep_info_buffer.extend(stats.episodes)
            rewards.append(stats.total_reward)
            episodes.append(len(stats.episodes))
        self._learner_rewards = np.asarray(rewards)
        self._learner_episodes = int(np.mean(episodes))

    def _update_trace_info(self, traces: TraceBatch) -> None:
        assert self.ep_info_buffer is not None
        returns = traces.returns.tolist()[-self._stats_window_size :]
        lengths = traces.lengths.tolist()[-self._stats_window_size :]
        self.ep_info_buffer.extend({"r": r, "l": int(n)} for r, n in zip(returns, lengths))

    # --- Algorithm 1, lines 11-20: gradients, personalisation, aggregation, master ---------------

    def train(self) -> None:
        """Alg. 1 lines 11-20 on the traces of :meth:`collect_rollouts`, then log the epoch."""
        if self._local_learners is not None:
            self._update_learning_rate(self.policy.optimizer)  # the server's
            gradients, losses = self._learner_pseudo_gradients()
        else:
            self._update_learning_rates()
            gradients, losses = self._local_gradients(self._local_traces)
            if self.local_update:
                self._local_update(gradients)
        self._server_update(gradients, losses)

    def _server_update(
        self, gradients: th.Tensor, losses: np.ndarray, nodes: Sequence[int] | None = None
    ) -> None:
        """
        Alg. 1 lines 12-20, the satellite's part of an epoch: personalise, aggregate, run the master, log.

        The Flower server (:mod:`sb3_fed.distributed.flower`) calls it with the gradients its
        clients sent, so both run the same update.

        :param gradients: mu_n of the nodes in ``nodes``, shape (len(nodes), D) (after ``on_local_gradients``).
        :param losses: Their local losses, shape (len(nodes),).
        :param nodes: The nodes the rows belong to, ascending (default: all N). A node left out
            (a Flower client that did not reply) takes no part in this epoch's personalisation,
            aggregation and means, and keeps its partition.
        """
        decision = self._personalize(gradients, nodes)
        mu = self._aggregate(gradients)
        if self._local_learners is not None:
            mu = self._local_learners.full_vector(mu)  # zero on the local (never aggregated) parameters
        steps = self._master_inner_loop(mu)
        self._end_epoch(losses, decision, steps, nodes)

    def _update_learning_rates(self) -> None:
        self._update_learning_rate(self.policy.optimizer)
        local_rate = self._local_lr_schedule(self._current_progress_remaining)
        for node in self.node_policies:
            if node is not self.policy:
                update_learning_rate(node.optimizer, local_rate)

    def _gpomdp_loss(self, policy: FedPolicy, traces: TraceBatch) -> th.Tensor:
        """1/B sum_i L_i with grad L_i = g(tau_i | theta) (Sec. IV.A, GPOMDP with normalised reward-to-go)."""
        weights = gpomdp_weights(
            traces.rewards, traces.mask, self.gamma, self.normalize_advantage, self.advantage_eps
        )
        return gpomdp_surrogate(policy_log_probs(policy, traces), weights, traces.mask).mean()

    def _local_gradients(self, traces: list[TraceBatch]) -> tuple[th.Tensor, np.ndarray]:
        """Alg. 1 line 11, Eq. (localG): mu_n = 1/B sum_i g(tau_{n,i} | theta^R_n) for every node."""
        gradients, losses = [], []
        for node, node_traces in enumerate(traces):
            policy = self.node_policies[node]
            loss = self._gpomdp_loss(policy, node_traces)
            check_finite(loss.detach(), f"node {node}, stage 'local loss' (epoch {self._n_epochs})")
            gradient = flat_grad(loss, list(policy.parameters()))
            check_finite(gradient, f"node {node}, stage 'local gradients' (epoch {self._n_epochs})")
            gradients.append(gradient)
            losses.append(float(loss.detach()))
        total_rewards = np.asarray([float(t.returns.mean()) for t in traces])
        return self._report_local_gradients(gradients, losses, total_rewards, self._epoch_local_batch)

    def _learner_pseudo_gradients(self) -> tuple[th.Tensor, np.ndarray]:
        """With ``local_learner``: each learner's ``train()``, then mu_n = theta_before - theta_after."""
        assert self._local_learners is not None
        gradients, losses = [], []
        for node in range(self.n_nodes):
            gradient, loss = self._local_learners.train(node, int(self._partition[node]), self.local_update)
            check_finite(gradient, f"node {node}, stage 'pseudo-gradient' (epoch {self._n_epochs})")
            gradients.append(gradient)
            losses.append(loss)
        return self._report_local_gradients(gradients, losses, self._learner_rewards, self._learner_episodes)

    def _report_local_gradients(
        self,
        gradients: list[th.Tensor],
        losses: list[float],
        total_rewards: np.ndarray,
        n_traces: int,
        nodes: Sequence[int] | None = None,
    ) -> tuple[th.Tensor, np.ndarray]:
        """Call the ``on_local_gradients`` hook and keep what the epoch's log needs (rows: ``nodes``, default all)."""
        nodes = range(self.n_nodes) if nodes is None else nodes
        data = LocalGradientsData(
            epoch=self._n_epochs,
            gradients=th.stack(gradients),
            losses=np.asarray(losses),
            total_rewards=total_rewards,
            n_traces=n_traces,
            partition=self._partition[list(nodes)].copy(),
            parameter_names=list(self._param_names),
        )
        dispatch(self._callback, "on_local_gradients", data)
        for row, node in enumerate(nodes):
            check_finite(
                data.gradients[row],
                f"node {node}, stage 'local gradients after callbacks' (epoch {self._n_epochs})",
            )
        self._epoch_total_rewards = data.total_rewards
        self._epoch_grad_norm = float(data.gradients.norm(dim=1).mean())
        return data.gradients, data.losses

    def _local_update(self, gradients: th.Tensor) -> None:
        """Sec. IV.A (not in Alg. 1): node n steps its local layers z < e_n along mu_n with its own optimizer."""
        for node, policy in enumerate(self.node_policies):
            keep = [layer < self._partition[node] for layer in self._param_layer]
            if not any(keep):
                continue
            set_flat_grad(policy.parameters(), gradients[node], keep)
            policy.optimizer.step()
            policy.optimizer.zero_grad(set_to_none=True)

    def _personalize(self, gradients: th.Tensor, nodes: Sequence[int] | None = None) -> PersonalizationResult:
        """
        Alg. 1 line 12 / Alg. 2: e_n^(c) = clip(e0 + Delta e_n^(c), 0, Z - 1), used from the next epoch.

        With ``nodes`` (rows of ``gradients``) the rule runs over those nodes only and the others keep
        their partition; ``decision.partition`` is then every node's, the other fields by row.
        """
        decision = self.personalization_strategy(gradients)
        dispatch(self._callback, "on_personalization", decision)
        partition = np.asarray(decision.partition, dtype=np.int64).reshape(-1)
        if nodes is None:
            self._partition = np.clip(partition.reshape(self.n_nodes), 0, self._n_layers - 1)
        else:
            nodes = list(nodes)
            if partition.size != len(nodes):
                partition = partition[nodes]  # a rule that answers for all N nodes (e.g. "none")
            self._partition = self._partition.copy()
            self._partition[nodes] = np.clip(partition, 0, self._n_layers - 1)
        decision.partition = self._partition.copy()
        return decision

    def _aggregate(self, gradients: th.Tensor) -> th.Tensor:
        """Alg. 1 line 13: mu^(c) = 1/N sum_n mu_n^(c) (or the configured aggregation strategy)."""
        data = AggregationData(
            epoch=self._n_epochs, gradients=gradients, mu=self.aggregation_strategy(gradients)
        )
        dispatch(self._callback, "on_aggregation", data)
        check_finite(data.mu, f"master, stage 'aggregation' (epoch {self._n_epochs})")
        return data.mu

    def _master_inner_loop(self, mu: th.Tensor) -> list[MasterStep]:
        """
        Alg. 1 lines 14-20: M ~ Geom(B / (B + b)); v_m = mu + kappa_m (Eqs. (globalG), (IW));
        theta^L_{m+1} = theta^L_m + eta v_m. With ``master=None``: one step along mu.
        """
        where = f"master (epoch {self._n_epochs})"
        hook = self._master_step_hook
        if self.master is None:
            n_steps = 1  # m = 0 only: v_0 = mu, no master traces
        else:
            n_steps = self._master.sample_length(self._rng, self._epoch_local_batch, self.master_batch)
        optimizer = self.policy.optimizer
        return self._master.run(
            self.policy, self._snapshot_policy, optimizer, mu, n_steps, self._sample_master, hook, where
        )

    def _sample_master(self) -> TraceBatch:
        """Alg. 1 lines 16-17: tau_j ~ p(. | theta^L_m), j = 1..b, from the virtual env (or the nodes' in turn)."""
        assert self.env is not None
        vec_env = self.env.master_vec_env(self._master_batches, self.master_batch)
        self._master_batches += 1
        return self._sample(vec_env, self.policy)

    def _master_step_hook(self, step: MasterStep) -> None:
        dispatch(self._callback, "on_master_step", step)

    # --- logging --------------------------------------------------------------------------

    def _end_epoch(
        self,
        losses: np.ndarray,
        decision: PersonalizationResult | None,
        steps: list[MasterStep],
        nodes: Sequence[int] | None = None,
    ) -> None:
        """Record the epoch's metrics and call the ``on_epoch_end`` hook (per-node rows: ``nodes``, default all)."""
        nodes = list(range(self.n_nodes)) if nodes is None else list(nodes)
        self._n_updates += len(steps)
        metrics: dict[str, Any] = {}
        rewards = self._epoch_total_rewards
        metrics["rollout/total_reward"] = float(np.mean(rewards))
        for node, value in zip(nodes, rewards):
            metrics[f"rollout/total_reward_node_{node}"] = float(value)
        metrics["train/local_loss"] = float(np.mean(losses))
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
        metrics["fed/grad_norm_mean"] = self._epoch_grad_norm
        metrics["fed/inner_loop_length"] = self._inner_loop_length(steps)
        metrics["time/epochs"] = self._n_epochs
        for key, value in metrics.items():
            self.logger.record(key, value)
        data = EpochData(self._n_epochs, metrics, self.num_traces, self.num_timesteps)
        if not dispatch(self._callback, "on_epoch_end", data):
            self._stop_requested = True

    def _inner_loop_length(self, steps: list[MasterStep]) -> float:
        return float(len(steps))

    def dump_logs(self, iteration: int = 0) -> None:
        """Write the log: the epoch's metrics, ``time/traces`` and SB3's time and rollout keys."""
        self.logger.record("time/traces", self.num_traces)
        super().dump_logs(iteration)

    # --- prediction ---------------------------------------------------------------------------

    def get_node_policy(self, node: int) -> FedPolicy:
        """
        Node n's personalised policy: its own layers z < e_n, the current global layers z >= e_n.

        The composition (Alg. 1 lines 4-8 with the latest partition) is done in place; it is the
        one the next epoch would do first, so calling this does not change training.

        :param node: Node index in [0, N - 1].
        :return: The node's policy (a :class:`~sb3_fed.fedpg.policies.FedPolicy`).
        """
        if isinstance(node, bool) or not isinstance(node, int | np.integer) or not 0 <= node < self.n_nodes:
            raise ValueError(f"node must be an integer in [0, {self.n_nodes - 1}], got {node!r}")
        self._compose(int(node))
        return self.node_policies[int(node)]

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
        node: int | None = None,
    ) -> tuple[Any, tuple[np.ndarray, ...] | None]:
        """
        Get the action of the global policy (``node=None``) or of node n's personalised policy.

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
            "_local_traces",
            "_callback",
            "_master",
            "_layer_groups",
            "_param_layer",
            "_param_names",
            "_local_lr_schedule",
            "_local_learners",
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts = ["policy", "policy.optimizer", "node_policies"]
        state_dicts += [f"node_policies.{node}.optimizer" for node in range(len(self.node_policies))]
        return state_dicts, []

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfFedPG],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: Any = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfFedPG:
        """
        Load a model saved with ``save()``: global policy, every node's parameters, every optimizer,
        the partition, the counters and the random generator.

        :param path: path to the file (or a file-like) where to load the agent from
        :param env: The federation to continue on, in any form the constructor accepts (for a
            single env id / env / factory, the saved ``n_nodes`` is used), or None for prediction only.
        :param device: Device on which the code should run.
        :param custom_objects: Dictionary of objects to replace upon loading (see SB3).
        :param print_system_info: Whether to print system info from the saved model.
        :param force_reset: Kept for SB3's signature (FedPG resets its envs for every batch anyway).
        :param kwargs: extra arguments to change the model when loading
        :return: new model instance with loaded parameters
        """
        if env is not None and not isinstance(env, FederatedVecEnv):
            data, _, _ = load_from_zip_file(path, device=device, custom_objects=custom_objects)
            if isinstance(path, io.BufferedIOBase):
                path.seek(0)
            assert data is not None
            n_nodes = data.get("n_nodes")
            spec, spec_nodes = env, None if _is_multi(env) else n_nodes
            env = FederatedVecEnv.from_spec(spec, spec_nodes, data.get("env_kwargs"))
            attach_node_envs(env, spec, spec_nodes, data.get("env_kwargs"))
            if env.n_nodes != n_nodes:
                raise ValueError(f"env: the saved model has {n_nodes} nodes, the env given {env.n_nodes}")
        return super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)


FedPG = FederatedPolicyGradient


class IndependentSVRPG(FederatedPolicyGradient):
    """
    The paper's non-federated baseline "SVRPG" (Sec. V.A): every node learns alone with SVRPG.

    Each epoch, node n takes the snapshot theta_tilde_n = theta_n, estimates mu_n from B traces
    of its own env (GPOMDP), draws M_n ~ Geom(B / (B + b)) and runs the SVRPG inner loop with b
    traces of its own env per step, with its own optimizer. No information is shared: there is
    no global policy. ``model.policy`` *is* node 0's policy (so SB3 tools and ``predict(obs)``
    work); ``predict(obs, node=n)`` uses node n's. Logged keys are FedPG's, with
    ``fed/inner_loop_length`` the mean M_n and the gradient distances logged for comparison
    (``fed/partition_node_{n}`` is 0: nothing is shared). FedCallback hooks: ``on_local_gradients``,
    ``on_master_step`` (for each node's inner steps, ``data.node`` set) and ``on_epoch_end``.

    :param policy: The policy model to use (``"HybridMlpPolicy"``, ``"MlpPolicy"`` or a class).
    :param env: The nodes, as for :class:`FederatedPolicyGradient` (a virtual env is not used).
    :param local_batch: B: snapshot traces per node per epoch, uniform on [low, high].
    :param master_batch: b: traces per inner step of each node.
    :param learning_rate: Step size of every node (Adam by default), float or schedule.
    :param gamma: Discount factor of the reward-to-go.
    :param normalize_advantage: Per-trajectory normalisation of the reward-to-go.
    :param advantage_eps: Added to the std in that normalisation.
    :param iw: ``"trajectory"`` or ``"per_step"`` importance weights.
    :param iw_clip: Truncation of the importance weights, or None.
    :param inner_loop: ``"scsg"`` or ``"fedpg_br"`` inner-loop length convention.
    :param n_nodes: Number of nodes when ``env`` is a single env id / env / factory.
    :param env_kwargs: Keyword arguments of ``gym.make`` / ``gym.make_vec`` for env ids.
    :param max_episode_steps: Cap on a trace's length.
    :param stats_window_size: Window size for the rollout logging.
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param monitor_wrapper: Wrap ``model.env`` in a ``Monitor``.
    :param policy_kwargs: additional arguments to be passed to the policy on creation
    :param verbose: Verbosity level.
    :param seed: Seed for the pseudo random generators
    :param device: Device on which the code should be run.
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    """

    def __init__(
        self,
        policy: str | type[FedPolicy],
        env: Any,
        local_batch: int | tuple[int, int] = (60, 70),
        master_batch: int = 32,
        learning_rate: float | Schedule = 1e-3,
        gamma: float = 0.99,
        normalize_advantage: bool = True,
        advantage_eps: float = 1e-8,
        iw: str = "trajectory",
        iw_clip: float | None = 10.0,
        inner_loop: str = "scsg",
        n_nodes: int | None = None,
        env_kwargs: dict[str, Any] | None = None,
        max_episode_steps: int | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        monitor_wrapper: bool = True,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        super().__init__(
            policy,
            env,
            personalization="none",
            e0=0,
            local_batch=local_batch,
            master_batch=master_batch,
            master="svrpg",
            learning_rate=learning_rate,
            local_learning_rate=None,
            gamma=gamma,
            normalize_advantage=normalize_advantage,
            advantage_eps=advantage_eps,
            local_update=False,
            iw=iw,
            iw_clip=iw_clip,
            inner_loop=inner_loop,
            n_nodes=n_nodes,
            env_kwargs=env_kwargs,
            max_episode_steps=max_episode_steps,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            monitor_wrapper=monitor_wrapper,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=_init_setup_model,
        )

    def _make_node_policies(self) -> list[FedPolicy]:
        """Node 0 is ``self.policy``; the others start as copies of it."""
        return [self.policy, *super()._make_node_policies()[1:]]

    def _compose(self, node: int) -> None:
        """No composition: nodes share nothing."""

    def train(self) -> None:
        """Per node: mu_n from its B traces, then its own SVRPG inner loop on its own env."""
        self._update_learning_rates()
        gradients, losses = self._local_gradients(self._local_traces)
        decision = self.personalization_strategy(gradients)  # distances only, for the logs
        steps: list[MasterStep] = []
        assert self.env is not None
        for node, policy in enumerate(self.node_policies):
            self._snapshot_policy.load_state_dict(policy.state_dict())
            n_steps = self._master.sample_length(self._rng, self._epoch_local_batch, self.master_batch)
            sample = self._node_sampler(node, policy)
            steps += self._master.run(
                policy,
                self._snapshot_policy,
                policy.optimizer,
                gradients[node],
                n_steps,
                sample,
                self._master_step_hook,
                where=f"node {node} (epoch {self._n_epochs})",
                node=node,
            )
        self._end_epoch(losses, decision, steps)

    def _node_sampler(self, node: int, policy: FedPolicy) -> Callable[[], TraceBatch]:
        def sample() -> TraceBatch:
            assert self.env is not None
            return self._sample(self.env.node_vec_env(node, self.master_batch), policy)

        return sample

    def _count_loops(self, steps: list[MasterStep]) -> list[int]:
        return [sum(1 for step in steps if step.node == node) for node in range(self.n_nodes)]

    def _inner_loop_length(self, steps: list[MasterStep]) -> float:
        return float(np.mean(self._count_loops(steps)))

    def get_node_policy(self, node: int) -> FedPolicy:
        """
        :param node: Node index in [0, N - 1].
        :return: Node n's policy.
        """
        if isinstance(node, bool) or not isinstance(node, int | np.integer) or not 0 <= node < self.n_nodes:
            raise ValueError(f"node must be an integer in [0, {self.n_nodes - 1}], got {node!r}")
        return self.node_policies[int(node)]

    def _update_learning_rates(self) -> None:
        for node in self.node_policies:
            update_learning_rate(node.optimizer, self.lr_schedule(self._current_progress_remaining))
        self.logger.record("train/learning_rate", self.lr_schedule(self._current_progress_remaining))
