"""FedPG: federated policy gradient with adaptive personalisation (paper Sec. IV, Algorithms 1 and 2).

One epoch c of :meth:`FederatedPolicyGradient.learn` is one pass of Algorithm 1, through the
epoch API of :class:`~sb3_fed.fedpg.base.FederatedAlgorithm`:

====================================  =================================================  ==========================
Algorithm 1                           method                                             module
====================================  =================================================  ==========================
line 2   theta_tilde <- theta^L       :meth:`~FederatedPolicyGradient.begin_epoch`
lines 4-8  layer-wise composition     :meth:`~FederatedPolicyGradient.local_round`       :mod:`sb3_fed.personalization`
lines 9-11 B traces, mu_n, local step  the local estimator's ``local_round``             :mod:`sb3_fed.gpomdp`, :mod:`sb3_fed.local_learners`
line 12  Delta e_n, Alg. 2            :meth:`~FederatedPolicyGradient._personalize`      :mod:`sb3_fed.personalization`
line 13  mu = mean_n mu_n             :meth:`~FederatedPolicyGradient._aggregate`        :mod:`sb3_fed.aggregation`
lines 14-20 SVRPG inner loop          :meth:`~FederatedPolicyGradient._master_inner_loop`  :mod:`sb3_fed.master`
====================================  =================================================  ==========================

Lines 12-20 are :meth:`~FederatedPolicyGradient.server_update`. The kind of node update is a
strategy object (:class:`~sb3_fed.local_round.LocalEstimator`): the paper's GPOMDP estimator, or
any SB3 ``OnPolicyAlgorithm`` as every node's learner (``local_learner=PPO``), whose parameter
change is mu_n (:mod:`sb3_fed.local_learners`); nothing below branches on which it is.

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
import warnings
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.common.utils import FloatSchedule
from torch import nn

from sb3_fed.aggregation import AggregationStrategy, make_aggregation
from sb3_fed.callbacks import AggregationData, dispatch
from sb3_fed.common.checks import check_positive_int, check_rate
from sb3_fed.estimators import check_finite
from sb3_fed.faults import RandomActionPolicy, apply_faults, make_faults
from sb3_fed.fedpg.base import PAPER_TRACE_BUDGET, FederatedAlgorithm, is_multi
from sb3_fed.fedpg.policies import FedPolicy
from sb3_fed.local_learners import (
    LearnerEstimator,
    LocalLearners,
    attach_node_envs,
    check_local_learner,
    complete_policy_kwargs,
    master_fallback,
    resolve_learner_policy,
)
from sb3_fed.local_round import LocalEstimator, LocalRound, NodeTask
from sb3_fed.master import MasterStep
from sb3_fed.node_momentum import NodeMomentum, make_node_momentum
from sb3_fed.personalization import (
    PersonalizationResult,
    PersonalizationStrategy,
    compose_,
    layer_index,
    make_personalization,
)
from sb3_fed.rollout import FederatedVecEnv, TraceBatch

MASTERS = ("svrpg", None)
#: Separates the attacks' random stream (seeded from the run's seed) from the model's own.
FAULT_STREAM = 0xFA017

__all__ = ["MASTERS", "PAPER_TRACE_BUDGET", "FedPG", "FederatedPolicyGradient"]


class FederatedPolicyGradient(FederatedAlgorithm):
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

    Conventions the paper leaves open (see also ``docs/design.md``):

    - Gradient *ascent* on J. The paper's g is a loss gradient, so mu_n, kappa_m and v_m are
      loss gradients here too and every update is an optimizer step on them (Adam by default).
    - B^(c) ~ U{local_batch} is drawn once per epoch and used by every node (the paper's
      single B^(c)); it also sets the inner-loop length M ~ Geom(B / (B + b)).
    - Nodes start as copies of the global policy. With ``local_update=True`` (default, the
      paper's text) each node applies its own mu_n to its local layers z < e_n (the partition
      in force while it sampled), with its own optimizer, right after computing mu_n, as a
      remote node does (so a callback that replaces the reported gradients does not change it);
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
        the epoch's typical gradient distance, the median of the nodes' median distances (scale-free). Measured at the paper's setting,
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
    :param faults: Faulty or Byzantine nodes, ``{node: fault}`` with a fault name of
        :data:`sb3_fed.faults.FAULTS` (``"random_noise"``, ``"random_action"``, ``"sign_flip"``,
        ``"fedpg_attack"``, ``"little_is_enough"``, ``"crash"``) or a :class:`~sb3_fed.faults.Fault`;
        nodes given the same name collude. A faulty node computes its local round as usual (a
        ``random_action`` node acts uniformly at random) and sends what its fault makes of its
        gradient (nothing, for a crash). Checked against what ``aggregation`` tolerates. See
        ``docs/modules/byzantine.md``.
    :param node_momentum: None (the paper: each node sends its gradient mu_n), a weight beta in
        [0, 1) or a :class:`~sb3_fed.node_momentum.NodeMomentum`: each node then sends the momentum
        m_n = beta m_n + (1 - beta) mu_n of its gradients (Karimireddy et al., 2021), before any
        fault acts on it; the aggregation rule (Alg. 1 line 13) and the personalisation (Alg. 2)
        see the momenta. Beyond the paper, made for the robust rules (``docs/modules/byzantine.md``).
    :param node_seeding: ``"sequential"`` (default): the seeds of every batch come from the model's
        generator in a fixed order; ``"per_node"``: node n's batch of epoch c is seeded from
        (seed, n, c) alone, the scheme of the Flower federation, which then matches this model exactly.
        Native estimator only (local learners seed their own nodes).
    :param credit: How the GPOMDP estimator credits the action's components (:mod:`sb3_fed.credit`):
        ``"joint"`` (the paper, default): the whole action by the normalised reward-to-go;
        ``"factored"`` (beyond the paper): components the env declares as changing no state
        (``action_dynamics``, e.g. the RIS phases of ``SAGIN-Hotspot-v0``) by their own slot's
        reward, baselined by the batch mean at that slot; the same gradient in expectation, with
        less variance (``docs/modules/credit.md``); ``"factored-slot"`` (beyond the paper): the
        same, and the other components' reward-to-go baselined per slot too instead of per
        trajectory. An env that declares nothing is refused.
        Native estimator only; used by the nodes and the SVRPG master alike.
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
        faults: dict[int, Any] | None = None,
        node_momentum: float | NodeMomentum | None = None,
        node_seeding: str = "sequential",
        credit: str = "joint",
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
        node_momentum_strategy = make_node_momentum(node_momentum)
        if faults is not None and not isinstance(faults, dict):
            raise ValueError(f"faults must be a dict {{node: fault}} or None, got {type(faults).__name__}")
        if master not in MASTERS:
            raise ValueError(f"master must be one of {MASTERS}, got {master!r}")
        if local_learning_rate is not None:
            check_rate("local_learning_rate", local_learning_rate)
        if n_nodes is not None:
            n_nodes = check_positive_int("n_nodes", n_nodes)
        if credit != "joint" and local_learner is not None:
            raise ValueError(
                f"credit={credit!r} applies to the native GPOMDP estimator only: a local learner has its own loss"
            )
        if node_seeding != "sequential" and local_learner is not None:
            raise ValueError(
                "node_seeding='per_node' applies to the native estimator only: local learners seed their own nodes"
            )
        if threshold_mode == "relative" and tuple(thresholds) == (2.5, 3.0):
            warnings.warn(
                "threshold_mode='relative' with the paper's absolute thresholds (2.5, 3.0): every node is then "
                "'close' (2.5 x the median distance). Pass relative thresholds, e.g. thresholds=(0.9, 1.0).",
                UserWarning,
                stacklevel=2,
            )
        fed_env = None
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
            fed_env = env
        else:
            local_learner_kwargs = check_local_learner(local_learner, local_learner_kwargs)
            local_learner_n_envs = check_positive_int("local_learner_n_envs", local_learner_n_envs)
            server_learning_rate = 1.0 if server_learning_rate is None else server_learning_rate
            check_rate("server_learning_rate", server_learning_rate)
            policy = resolve_learner_policy(local_learner, policy)
            master = master_fallback(master, policy, local_learner)
            if env is not None:
                fed_env = FederatedVecEnv.from_spec(env, n_nodes, env_kwargs, monitor_wrapper)
                attach_node_envs(fed_env, env, n_nodes, env_kwargs)
                policy_kwargs = complete_policy_kwargs(policy, policy_kwargs, fed_env)

        super().__init__(
            policy,
            fed_env,
            learning_rate=learning_rate,
            local_batch=local_batch,
            master_batch=master_batch,
            gamma=gamma,
            normalize_advantage=normalize_advantage,
            advantage_eps=advantage_eps,
            iw=iw,
            iw_clip=iw_clip,
            inner_loop=inner_loop,
            node_seeding=node_seeding,
            credit=credit,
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
        )
        self.personalization = personalization
        self.e0 = e0
        self.thresholds = tuple(thresholds)
        self.threshold_mode = threshold_mode
        self.master = master
        self.local_learning_rate = local_learning_rate
        self.local_update = local_update
        self.aggregation = aggregation
        self.faults = faults
        self.node_momentum = node_momentum
        self.node_momentum_strategy = node_momentum_strategy
        self._fault_seed: int | None = None
        self.local_learner = local_learner
        self.local_learner_kwargs = local_learner_kwargs
        self.local_learner_n_envs = local_learner_n_envs
        self.server_learning_rate = server_learning_rate
        self.layer_map = layer_map
        self.personalization_strategy = personalization_strategy
        self.aggregation_strategy = aggregation_strategy
        self._local_learners: LocalLearners | None = None
        self._local_learner_state: dict[str, Any] | None = None

        if _init_setup_model:
            self._setup_model()

    # --- construction ---------------------------------------------------------------------

    def _setup_model(self) -> None:
        """The base's set-up, then the partition e_n^(0) = e0 and the personalisation rule."""
        self.thresholds = tuple(self.thresholds)
        local_rate = self.learning_rate if self.local_learning_rate is None else self.local_learning_rate
        self._local_lr_schedule = FloatSchedule(local_rate)
        super()._setup_model()
        self.personalization_strategy.setup(self.n_nodes, self._n_layers)
        if self._partition is None:
            self._partition = self.personalization_strategy.initial_partition()
        self.aggregation_strategy.setup(self.n_nodes)
        faults = getattr(self, "faults", None)  # models saved before the argument have none
        if faults:  # save() writes JSON, whose keys are strings: node "3" is node 3
            faults = {int(k) if isinstance(k, str) and k.isdigit() else k: v for k, v in faults.items()}
            self.faults = faults
        self._faults = make_faults(faults, self.n_nodes, self.aggregation_strategy)
        if getattr(self, "node_momentum_strategy", None) is not None:  # older models have none
            self.node_momentum_strategy.setup(self.n_nodes)
        if self._faults and getattr(self, "_fault_seed", None) is None:
            # not drawn from the model's generator: the honest part of a run stays the fault-free run's
            entropy = np.random.SeedSequence().entropy if self.seed is None else int(self.seed)
            self._fault_seed = int(np.random.SeedSequence([FAULT_STREAM, entropy]).generate_state(1)[0])

    def _setup_policies(self) -> None:
        if self.local_learner is None:
            super()._setup_policies()
            self._param_layer = layer_index(self.policy, self._layer_groups)
            return
        # One learner per node; the global model has the learners' architecture.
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

    def _node_lr_schedule(self) -> Schedule:
        return self._local_lr_schedule

    def _local_update_enabled(self) -> bool:
        return bool(self.local_update)

    def _make_local_estimator(self) -> LocalEstimator:
        if self._local_learners is not None:
            return LearnerEstimator(self._local_learners, self.local_update)
        return self.gpomdp

    @classmethod
    def _federation_for_load(cls, env: Any, data: dict[str, Any]) -> FederatedVecEnv:
        fed_env = super()._federation_for_load(env, data)
        n_nodes = None if is_multi(env) else data.get("n_nodes")
        attach_node_envs(fed_env, env, n_nodes, data.get("env_kwargs"))
        return fed_env

    # --- Algorithm 1, lines 2-11: the nodes' part -------------------------------------------------

    def _update_learning_rates(self) -> None:
        """The master's step size; a local learner's schedule is the server's (theta <- theta - eta_s mu)."""
        self._update_learning_rate(self.policy.optimizer)

    def local_round(self) -> LocalRound:
        """
        Alg. 1 lines 4-11: compose every node's personalised policy, then the local estimator's round;
        with ``node_momentum`` each node turns its gradient into its momentum, then faulty nodes
        (``faults``) send what their fault makes of that.

        :return: What the nodes send (gradients mu_n or momenta m_n, losses, rewards, counts).
        """
        local = super().local_round()
        momentum = getattr(self, "node_momentum_strategy", None)
        if momentum is not None:
            local.gradients = momentum(local.gradients, local.nodes)
        return self._send(local) if self._faults else local

    def _node_task(self, node: int) -> NodeTask:
        self._compose(node)
        task = super()._node_task(node)
        fault = self._faults.get(node)
        if fault is not None and fault.acts_randomly:
            task.policy = RandomActionPolicy(task.policy)  # a hardware fault: the node acts at random
        return task

    def _send(self, local: LocalRound) -> LocalRound:
        """The faulty nodes' messages: corrupted gradients, or none (a crash); seeded by (fault seed, epoch)."""
        generator = th.Generator(device=local.gradients.device)
        seed = np.random.SeedSequence([self._fault_seed, self._n_epochs]).generate_state(1)[0]
        generator.manual_seed(int(seed))
        sent = apply_faults(local.gradients, self._faults, generator)
        rows = [local.nodes.index(node) for node in sent.nodes]
        local.nodes = sent.nodes
        local.gradients = sent.gradients
        local.losses = np.asarray(local.losses)[rows]
        local.total_rewards = np.asarray(local.total_rewards)[rows]
        return local

    def _compose(self, node: int) -> None:
        """Alg. 1 lines 4-8: theta^R_n[z] keeps the node's own values for z < e_n, the global ones otherwise."""
        compose_(self.node_policies[node], self.policy, self._layer_groups, int(self._partition[node]))

    # --- Algorithm 1, lines 12-20: the satellite's part ----------------------------------------

    def server_update(self, local: LocalRound) -> None:
        """
        Alg. 1 lines 12-20: personalise, aggregate, run the master, log the epoch.

        :param local: The nodes' record (:meth:`local_round`, or a Flower server's
            :meth:`~sb3_fed.local_round.LocalRound.from_node_reports`). A node absent from
            ``local.nodes`` (a client that did not reply) takes no part in this epoch's
            personalisation, aggregation and means, and keeps its partition.
        """
        local = self._receive(local)
        decision = self._personalize(local.gradients, local.nodes)
        mu = self.local_estimator.to_global(self._aggregate(local.gradients, local.nodes))
        selected = getattr(self.aggregation_strategy, "selected", None)
        if selected is not None:  # a robust rule that keeps some nodes: how many it kept
            self.logger.record("fed/aggregation_kept", int(np.asarray(selected).sum()))
        steps = self._master_inner_loop(mu)
        self._log_epoch(local, decision, steps, float(len(steps)))

    def _personalize(self, gradients: th.Tensor, nodes: list[int]) -> PersonalizationResult:
        """
        Alg. 1 line 12 / Alg. 2: e_n^(c) = clip(e0 + Delta e_n^(c), 0, Z - 1), used from the next epoch.

        The rule runs over ``nodes`` (the rows of ``gradients``); the others keep their partition.
        ``decision.partition`` is then every node's, the other fields by row.
        """
        decision = self.personalization_strategy(gradients)
        dispatch(self._callback, "on_personalization", decision)
        partition = np.asarray(decision.partition, dtype=np.int64).reshape(-1)
        if partition.size != len(nodes):
            partition = partition[nodes]  # a rule that answers for all N nodes (e.g. "none")
        new_partition = self._partition.copy()
        new_partition[nodes] = np.clip(partition, 0, self._n_layers - 1)
        self._partition = new_partition
        decision.partition = self._partition.copy()
        return decision

    def _aggregate(self, gradients: th.Tensor, nodes: list[int]) -> th.Tensor:
        """Alg. 1 line 13: mu^(c) = 1/N sum_n mu_n^(c) (or the configured aggregation strategy) over the rows of ``nodes``."""
        self.aggregation_strategy.update_context(self._epoch_local_batch)
        self.aggregation_strategy.update_senders(nodes)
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
        if self.master is None:
            n_steps = 1  # m = 0 only: v_0 = mu, no master traces
        else:
            n_steps = self._master.sample_length(self._rng, self._epoch_local_batch, self.master_batch)
        return self._master.run(
            self.policy,
            self._snapshot_policy,
            self.policy.optimizer,
            mu,
            n_steps,
            self._sample_master,
            self._master_step_hook,
            where,
        )

    def _sample_master(self) -> TraceBatch:
        """Alg. 1 lines 16-17: tau_j ~ p(. | theta^L_m), j = 1..b, from the virtual env (or the nodes' in turn)."""
        assert self.env is not None
        vec_env = self.env.master_vec_env(self._master_batches, self.master_batch)
        self._master_batches += 1
        return self._sample_batch(vec_env, self.policy)

    def use_aggregation(self, aggregation: str | AggregationStrategy, **kwargs: Any) -> None:
        """
        Replace the aggregation rule (Alg. 1 line 13), e.g. the one a remote server's run config names.

        :param aggregation: A rule's name (``sb3_fed.aggregation``) or an ``AggregationStrategy``.
        :param kwargs: The named rule's parameters.
        """
        strategy = make_aggregation(aggregation, **kwargs)
        strategy.setup(self.n_nodes)
        self.aggregation, self.aggregation_strategy = aggregation, strategy

    # --- prediction ---------------------------------------------------------------------------

    def get_node_policy(self, node: int) -> FedPolicy:
        """
        Node n's personalised policy: its own layers z < e_n, the current global layers z >= e_n.

        The composition (Alg. 1 lines 4-8 with the latest partition) is done in place; it is the
        one the next epoch would do first, so calling this does not change training.

        :param node: Node index in [0, N - 1].
        :return: The node's policy (a :class:`~sb3_fed.fedpg.policies.FedPolicy`).
        """
        node = self._check_node(node)
        self._compose(node)
        return self.node_policies[node]


FedPG = FederatedPolicyGradient
