"""The paper's evaluation (Sec. V), declared once: budgets, experiments and their runs.

Every run of the paper is a :class:`RunSpec`: a method, its personalisation settings, a seed
and the budget's problem size. An :class:`Experiment` is a set of *groups* (one curve of a
figure: a method, a threshold pair, an initial partition) times the seeds. The registry
:data:`EXPERIMENTS` holds the paper's experiments:

=======================  ==========================  =============================================
experiment               paper                       groups (x seeds)
=======================  ==========================  =============================================
``training_comparison``  Figs. 5-8                   FedPG-AP, FedPG-NP, FedPG-FP, SVRPG
``thresholds``           Table II, Figs. 9-10        FedPG-AP with (2.0, 2.5), (2.0, 3.0),
                                                     (2.5, 3.0), (2.5, 3.5), (3.0, 3.5); e0 = 1
``initial_partition``    Figs. 11-12                 FedPG-AP with e0 in {0, 1, 2}
``validation``           Figs. 13-14                 no training of its own: the median runs of
                                                     ``training_comparison``, 100 fresh envs each
``local_learners``       (notebook 06)               FedPG-AP with GPOMDP, PPO and A2C as the local
                                                     learner
``byzantine``            (notebook 08; FedPG-BR's    CartPole, 10 nodes, 0 or 3 Byzantine, each
                         Fig. 2)                     attack x the mean and the 6 robust rules;
                                                     SAGIN, 1 of 5 faulty, 4 attacks x mean,
                                                     ``fedpg_br``, ``multi_krum``, ``median``
``system_model``         Figs. 2-3                   no training: env statistics
=======================  ==========================  =============================================

Budgets (:data:`BUDGETS`):

- ``paper``: the paper's settings (Sec. V.A): default env (N = 5, K = 10, M = 120, C = 50,
  T = 30), network 1024-512-256, B in [60, 70], b = 32, 30,000 traces, 5 seeds.
- ``quick``: the whole grid in minutes (CI, a first look): K = 5, M = 16, C = 8, T = 10,
  network 64-64-64, B in [8, 10], b = 4, 1,200 traces, 2 seeds.
- ``test``: seconds per run, for the test suite.

The CartPole runs of ``byzantine`` take FedPG-BR's setting (:data:`CARTPOLE_SETTINGS`) whatever
the budget; the budget sets their traces per node (1,000 / 200 / 20), seeds (3 / 2 / 1) and
greedy evaluations (``Budget.cartpole_*``). Its SAGIN runs take the budget's federation with 5
seeds at ``paper`` and ``quick`` (``Budget.byzantine_sagin_seeds``).

The paper's windows "early 0-8,000 traces" (loss slope, Fig. 8) and "final 10,000 traces"
(late-stage std, insets of Figs. 5, 9, 11) are scaled to the budget:
:attr:`Budget.early_traces` = 8/30 and :attr:`Budget.final_traces` = 1/3 of its traces.

Thresholds. At our gradient scale the paper's absolute thresholds (2.5, 3.0) always trigger
(``||mu_n||`` is about 35-90 at the paper's network; see ``FedPG(thresholds=...)``), so every
node but the median one is sent to e0 - 1 every epoch. The experiments are declared with the
paper's absolute thresholds; ``threshold_mode="relative"`` (``sagin-fed run ... --threshold-mode
relative``) runs the same grid with thresholds as multiples of the epoch's median pairwise
gradient distance, mapped from the paper's pairs by the fixed affine map
r = 0.9 + 0.2 (a - 2.5) (:data:`RELATIVE_THRESHOLDS`): the paper's (2.5, 3.0) becomes (0.9, 1.0),
the split FedPG's docstring measured at the paper's setting, and the order of the buffer areas
of Table II is kept. Relative results go to their own folder (``EXPERIMENT-relative``) and are
never mixed with absolute ones.

Every result folder stores :data:`CONFIG_VERSION` and the run's :meth:`RunSpec.config_hash`
(hash of everything that changes its numbers); the runner refuses a folder written by another
version or config.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

from sagin_envs.config import SystemConfig
from sb3_fed.common.checks import (
    check_choice,
    check_float,
    check_int,
    check_pair,
    check_positive_int,
    check_range,
)
from sb3_fed.common.constants import (
    PAPER_EARLY_TRACES,
    PAPER_FINAL_TRACES,
    PAPER_THRESHOLDS,
    PAPER_TRACES,
    THRESHOLD_MODES,
)

#: Version of the experiment declarations and of the results layout. Bump it whenever a change
#: makes stored results incomparable (a new default, another metric definition).
CONFIG_VERSION = 1

#: method -> (label, constructor settings). ``svrpg`` is :class:`~sb3_fed.IndependentSVRPG`.
METHODS: dict[str, tuple[str, dict[str, Any]]] = {
    "fedpg-ap": ("FedPG-AP", {"personalization": "adaptive"}),
    "fedpg-np": ("FedPG-NP", {"personalization": "none"}),
    "fedpg-fp": ("FedPG-FP", {"personalization": "fixed"}),
    "svrpg": ("SVRPG", {}),
    "ppo-local": ("FedPG-AP (PPO local)", {"personalization": "adaptive", "local_learner": "PPO"}),
    "a2c-local": ("FedPG-AP (A2C local)", {"personalization": "adaptive", "local_learner": "A2C"}),
}
#: The threshold pairs of Table II, in its order.
PAPER_THRESHOLD_PAIRS: tuple[tuple[float, float], ...] = (
    (2.0, 2.5),
    (2.0, 3.0),
    (2.5, 3.0),
    (2.5, 3.5),
    (3.0, 3.5),
)
#: Paper's (absolute) pair -> relative pair, r = 0.9 + 0.2 (a - 2.5) (see the module docstring).
RELATIVE_THRESHOLDS: dict[tuple[float, float], tuple[float, float]] = {
    (2.0, 2.5): (0.8, 0.9),
    (2.0, 3.0): (0.8, 1.0),
    (2.5, 3.0): (0.9, 1.0),
    (2.5, 3.5): (0.9, 1.1),
    (3.0, 3.5): (1.0, 1.1),
}
PAPER_E0 = 1
#: heads of the RIS logits (``FedPolicy(output_activation=...)``): None is the linear head
OUTPUT_ACTIVATIONS: tuple[str | None, ...] = (None, "sigmoid")
#: where the RIS phase logits come from (``FedPolicy(phase_logits=...)``): the head, or one vector
#: (``"tied"``: a row shared by the elements plus their offsets); spelled out so that runs need no torch
PHASE_LOGITS = ("state", "constant", "tied")
#: the sources that are one learned vector, with its own step-size multiple ``phase_lr_scale``
PHASE_VECTORS = ("constant", "tied")
#: the GPOMDP estimator's credit rules (``FedPG(credit=...)``, :data:`sb3_fed.credit.CREDIT_RULES`;
#: spelled out here so that describing runs needs no torch)
CREDITS = ("joint", "factored", "factored-slot")
#: the environments a run can train on: ``"sagin"`` (the paper's federation of hotspots,
#: ``sagin_envs.make_federation``) or ``"CartPole-v1"`` (N identical nodes, FedPG-BR's benchmark)
ENV_IDS = ("sagin", "CartPole-v1")
CARTPOLE = "CartPole-v1"
#: names of :func:`sb3_fed.aggregation.make_aggregation` (listed here, so that the grid imports no torch)
AGGREGATION_NAMES = (
    "mean",
    "median",
    "trimmed_mean",
    "geometric_median",
    "krum",
    "multi_krum",
    "fedpg_br",
    "centered_clip",
    "bucketing",
    "history_krum",
    "sign_guard",
)
#: names of :data:`sb3_fed.faults.FAULTS`
FAULT_NAMES = ("random_noise", "random_action", "sign_flip", "fedpg_attack", "little_is_enough", "crash")
#: FedPG-BR's CartPole setting (Fan et al., NeurIPS 2021, Sec. 5 and its ``options.py``): 10 agents,
#: policy 16-16 ReLU, Adam lr 1e-3, B ~ U{12..20}, b = 4, gamma = 0.999; its inner loop
#: M ~ Geom with mean 1 + B / b (``FedPG(inner_loop="fedpg_br")``) and ReLU are set by
#: :func:`sb3_fed.experiments.models.build_model` for every CartPole run
CARTPOLE_SETTINGS: dict[str, Any] = {
    "n_hotspots": 10,
    "env_kwargs": {},
    "net_arch": (16, 16),
    "local_batch": (12, 20),
    "master_batch": 4,
    "learning_rate": 1e-3,
    "gamma": 0.999,
    "e0": 0,
}


def _names(mapping: Mapping[str, Any]) -> str:
    return ", ".join(mapping)


def _check_env_kwargs(env_kwargs: Any) -> dict[str, Any]:
    """Validate env arguments against ``SystemConfig`` (keys and values) and make them JSON-ready."""
    if not isinstance(env_kwargs, Mapping):
        raise ValueError(f"env_kwargs must be a dict of SystemConfig fields, got {env_kwargs!r}")
    valid = SystemConfig.field_names()
    unknown = sorted(set(env_kwargs) - set(valid))
    if unknown:
        raise ValueError(f"env_kwargs: unknown keys {unknown}; valid keys: {', '.join(valid)}")
    SystemConfig(**dict(env_kwargs))  # validates the values (raises ValueError with the field name)
    return {
        key: list(value) if isinstance(value, tuple) else value for key, value in sorted(env_kwargs.items())
    }


@dataclass(frozen=True)
class Budget:
    """
    The problem size and training budget shared by every run of a grid.

    :param name: ``"paper"``, ``"quick"`` or ``"test"``
    :param total_traces: traces per run, local and master (paper: 30,000)
    :param n_seeds: default number of seeds (runs per group; paper: 5)
    :param n_hotspots: N, local nodes (paper: 5)
    :param env_kwargs: ``SystemConfig`` fields of every hotspot (paper: none, the defaults)
    :param net_arch: hidden layers of the policy (paper: 1024-512-256, Tanh)
    :param local_batch: B ~ U[low, high] traces per node and epoch (paper: [60, 70])
    :param master_batch: b, traces per master inner step (paper: 32)
    :param learning_rate: step size of the master and the nodes (Adam)
    :param checkpoint_every: save a checkpoint every this many epochs
    :param eval_runs: fresh environments per node in the validation (paper: 100)
    :param system_episodes: episodes per link budget for the system-model statistics (Figs. 2-3)
    :param system_env_kwargs: env of the system-model statistics (default: the paper's env)
    :param learner_steps: with a local learner (PPO / A2C): env steps per node and round, B x T at
        the budget's mean B, so a round samples as many traces as FedPG's epoch
    :param learner_envs: copies of its node's env each learner steps at once
        (``FedPG(local_learner_n_envs=...)``, natively batched); the learner's ``n_steps`` is
        ``learner_steps / learner_envs``. B copies of T steps: one whole trace per copy and round
    :param learner_batch: PPO's minibatch size
    :param learner_epochs: PPO's epochs per round
    :param learner_target_kl: PPO's ``target_kl``: a round's updates stop once the approximate
        KL divergence from the rollout policy passes 1.5 x this (SB3's remedy for updates that
        clipping does not hold back). The joint log-likelihood of the 2 + M action dimensions
        moves fast: without the limit, the 4 paper-budget PPO runs we started all ended in NaN
        pseudo-gradients within 13-17 rounds (a round's mean approx_kl reached 2.9e7; it was
        0.9-3.6 in the first round with one env copy per node, so not the batching's doing)
    :param cartpole_traces_per_node: CartPole runs (``byzantine``): traces per node as FedPG-BR
        counts them, all traces / (N + 1); a run's ``total_traces`` is this x (N + 1)
    :param cartpole_seeds: CartPole runs' default number of seeds
    :param cartpole_eval_every: CartPole runs: greedy evaluation of the global policy every this
        many epochs (and after the last), ``greedy_return`` in ``metrics.csv``
    :param cartpole_eval_episodes: episodes of each greedy evaluation
    :param byzantine_sagin_seeds: the SAGIN runs of ``byzantine``: default number of seeds (None:
        :attr:`n_seeds`)
    :param description: one line for ``--help`` and the docs
    """

    name: str
    total_traces: int
    n_seeds: int
    n_hotspots: int
    env_kwargs: dict[str, Any]
    net_arch: tuple[int, ...]
    local_batch: tuple[int, int]
    master_batch: int
    learning_rate: float
    checkpoint_every: int
    eval_runs: int
    system_episodes: int
    system_env_kwargs: dict[str, Any] = field(default_factory=dict)
    learner_steps: int = 1950
    learner_envs: int = 65
    learner_batch: int = 195
    learner_epochs: int = 10
    learner_target_kl: float | None = 0.02
    cartpole_traces_per_node: int = 1000
    cartpole_seeds: int = 3
    cartpole_eval_every: int = 3
    cartpole_eval_episodes: int = 10
    byzantine_sagin_seeds: int | None = None
    description: str = ""

    def __post_init__(self) -> None:
        if self.learner_envs < 1 or self.learner_steps % self.learner_envs:
            raise ValueError(
                f"Budget {self.name!r}: learner_envs must be >= 1 and divide learner_steps={self.learner_steps}, "
                f"got {self.learner_envs}"
            )

    def learner_kwargs(self, learner: str, gamma: float = 0.99) -> dict[str, Any]:
        """``local_learner_kwargs`` of ``learner`` (``"PPO"`` or ``"A2C"``) at this budget.

        One round is one rollout of :attr:`learner_steps` per node (``n_steps`` in each of the
        :attr:`learner_envs` copies, then ``train()``), with the budget's learning rate and the
        runs' gamma; PPO takes :attr:`learner_batch`, :attr:`learner_epochs` and
        :attr:`learner_target_kl`. Not in the paper: chosen to match FedPG's per-epoch sampling.
        """
        kwargs: dict[str, Any] = {
            "n_steps": self.learner_steps // self.learner_envs,
            "learning_rate": self.learning_rate,
            "gamma": gamma,
        }
        if learner == "PPO":
            kwargs.update(batch_size=self.learner_batch, n_epochs=self.learner_epochs)
            if self.learner_target_kl is not None:
                kwargs["target_kl"] = self.learner_target_kl
        return kwargs

    @property
    def early_traces(self) -> int:
        """The paper's early window, 0-8,000 of 30,000 traces, scaled to this budget (Fig. 8)."""
        return round(self.total_traces * PAPER_EARLY_TRACES / PAPER_TRACES)

    @property
    def final_traces(self) -> int:
        """The paper's final window, the last 10,000 of 30,000 traces, scaled (insets of Figs. 5, 9, 11)."""
        return round(self.total_traces * PAPER_FINAL_TRACES / PAPER_TRACES)


BUDGETS: dict[str, Budget] = {
    "paper": Budget(
        name="paper",
        total_traces=30_000,
        n_seeds=5,
        n_hotspots=5,
        env_kwargs={},
        net_arch=(1024, 512, 256),
        local_batch=(60, 70),
        master_batch=32,
        learning_rate=1e-3,
        checkpoint_every=10,
        eval_runs=100,
        system_episodes=400,
        description="the paper's settings: default env, net 1024-512-256, B in [60, 70], b = 32, "
        "30,000 traces, 5 seeds (7-10 minutes per run on a CPU core)",
    ),
    "quick": Budget(
        name="quick",
        total_traces=1200,
        n_seeds=2,
        n_hotspots=5,
        env_kwargs={"n_users": 5, "n_elements": 16, "phase_levels": 8, "horizon": 10},
        net_arch=(64, 64, 64),
        local_batch=(8, 10),
        master_batch=4,
        learning_rate=3e-3,
        checkpoint_every=5,
        eval_runs=100,
        system_episodes=100,
        learner_steps=90,
        learner_envs=9,
        learner_batch=45,
        learner_epochs=4,
        cartpole_traces_per_node=200,
        cartpole_seeds=2,
        cartpole_eval_every=2,
        cartpole_eval_episodes=5,
        byzantine_sagin_seeds=5,
        description="the whole grid in minutes (CI, a first look): K = 5, M = 16, C = 8, T = 10, "
        "net 64-64-64, B in [8, 10], b = 4, 1,200 traces, 2 seeds",
    ),
    "test": Budget(
        name="test",
        total_traces=80,
        n_seeds=2,
        n_hotspots=3,
        env_kwargs={"n_users": 3, "n_elements": 4, "phase_levels": 4, "horizon": 5},
        net_arch=(16, 16, 16),
        local_batch=(4, 5),
        master_batch=2,
        learning_rate=3e-3,
        checkpoint_every=2,
        eval_runs=8,
        system_episodes=8,
        system_env_kwargs={"n_users": 3, "n_elements": 4, "phase_levels": 4, "horizon": 5},
        learner_steps=20,
        learner_envs=4,
        learner_batch=10,
        learner_epochs=2,
        cartpole_traces_per_node=20,
        cartpole_seeds=1,
        cartpole_eval_every=1,
        cartpole_eval_episodes=2,
        description="seconds per run, for the test suite: N = 3, K = 3, M = 4, C = 4, T = 5, net 16-16-16, 80 traces",
    ),
}


def get_budget(name: str | Budget) -> Budget:
    """The budget called ``name`` (a :class:`Budget` is returned as is).

    :param name: one of :data:`BUDGETS`
    """
    if isinstance(name, Budget):
        return name
    if name not in BUDGETS:
        raise ValueError(f"unknown budget {name!r}; valid budgets: {_names(BUDGETS)}")
    return BUDGETS[name]


@dataclass(frozen=True)
class RunSpec:
    """
    One training run: everything that determines its numbers, validated on creation.

    :param method: one of :data:`METHODS` (``fedpg-ap``, ``fedpg-np``, ``fedpg-fp``, ``svrpg``,
        ``ppo-local``, ``a2c-local``)
    :param seed: training seed (``FedPG(seed=...)``); the federation is ``federation_seed``'s
    :param total_traces: budget in traces, local and master
    :param thresholds: (sigma_close, sigma_far) of Alg. 2 (used by the adaptive methods)
    :param threshold_mode: ``"absolute"`` (paper) or ``"relative"`` (multiples of the median distance)
    :param e0: initial partition (FedPG-AP / -FP), in [0, len(net_arch)]
    :param n_hotspots: N, local nodes
    :param federation_seed: seed of :func:`sagin_envs.make_federation` (same hotspots for every seed)
    :param env_kwargs: ``SystemConfig`` fields shared by the hotspots
    :param net_arch: hidden layers of the policy
    :param local_batch: B ~ U[low, high]
    :param master_batch: b
    :param learning_rate: step size (master and nodes)
    :param gamma: discount of the reward-to-go
    :param local_learner_kwargs: ``FedPG(local_learner_kwargs=...)`` of ``ppo-local`` / ``a2c-local``
        (default from the budget, :meth:`Budget.learner_kwargs`); empty for the other methods
    :param local_learner_n_envs: ``FedPG(local_learner_n_envs=...)`` of ``ppo-local`` / ``a2c-local``
        (default from the budget, :attr:`Budget.learner_envs`); 1 for the other methods, whose
        config hash leaves it out
    :param output_activation: head of the RIS logits: None (linear) or ``"sigmoid"`` (the paper's
        "Sigmoid output", Sec. V.A; ``FedPolicy(output_activation=...)``)
    :param credit: ``"joint"`` (the paper's GPOMDP estimator), ``"factored"`` (phases credited
        with their own slot's reward, :mod:`sb3_fed.credit`) or ``"factored-slot"`` (the same, and
        the flight's reward-to-go baselined per slot); native methods only
    :param local_learning_rate: the nodes' step size (``FedPG(local_learning_rate=...)``); None:
        tied to ``learning_rate``. FedPG methods only
    :param iw_clip: truncation of the master's importance weights (``FedPG(iw_clip=...)``); None:
        none
    :param adam_betas: Adam's (beta1, beta2) of the policy's optimizer
    :param adam_eps: Adam's eps (default 1e-5, SB3's ``ActorCriticPolicy`` value)
    :param head_gain: orthogonal-initialisation gain of the output head (``FedPolicy(head_gain=...)``)
    :param phase_logits: ``"state"`` (the paper's network: the phase logits are head outputs),
        ``"constant"`` (one learned phase vector, ``FedPolicy(phase_logits=...)``) or ``"tied"`` (the
        vector as a row shared by the elements plus their offsets); every method (the local
        learners' :class:`~sb3_fed.common.hybrid_policy.HybridActorCriticPolicy` has the same option)
    :param phase_lr_scale: the phase vector's step size as a multiple of ``learning_rate``
        (``FedPolicy(phase_lr_scale=...)``, or the learner's ``learning_rate``), in (0, 1e4]; 1
        unless ``phase_logits`` is ``"constant"`` or ``"tied"``
    :param element_lr_scale: with ``phase_logits="tied"``, the element offsets' step size as a
        multiple of the phase vector's (``FedPolicy(element_lr_scale=...)``, beyond the paper), in
        (0, 1]; 1 otherwise
    :param lr_floor: the step sizes (master's, nodes', the phase vector's) decay linearly over the
        run from ``learning_rate`` to ``lr_floor x learning_rate`` (SB3's ``LinearSchedule`` on the
        progress remaining), in (0, 1]; 1: constant (the paper's ``eta``). Native methods only
    :param env_id: ``"sagin"`` (the paper's federation of ``n_hotspots`` hotspots) or
        ``"CartPole-v1"`` (``n_hotspots`` identical CartPole nodes, FedPG-BR's benchmark: FedPG's
        ``"MlpPolicy"`` with ReLU and ``inner_loop="fedpg_br"``; FedPG methods only, no ``env_kwargs``)
    :param aggregation: the server's rule, a name of :func:`sb3_fed.aggregation.make_aggregation`
        (``"mean"``, the paper's, ``"median"``, ``"trimmed_mean"``, ``"geometric_median"``, ``"krum"``,
        ``"multi_krum"``, ``"fedpg_br"``); FedPG methods only
    :param faults: faulty nodes, ``((node, fault name), ...)`` (a dict is accepted too), sorted by
        node; names of :data:`sb3_fed.faults.FAULTS` (``FedPG(faults=...)``); FedPG methods only
    :param node_momentum: beta of the nodes' momentum (``FedPG(node_momentum=...)``, beyond the
        paper), in [0, 1); 0: the nodes send their gradients (the paper). FedPG methods only
    :param greedy_eval_every: every this many epochs (and after the last), the greedy
        (deterministic) return of the global policy over ``greedy_eval_episodes`` fresh episodes,
        recorded as ``greedy_return`` in ``metrics.csv``; 0: none. CartPole only. Evaluating draws
        nothing from the model's generators, so it does not change the training
    :param greedy_eval_episodes: episodes per greedy evaluation (seeded by run seed and epoch)

    The fields from ``output_activation`` to ``greedy_eval_episodes`` came after the first stored results: at their defaults (the values
    those results ran with, :data:`LATER_FIELDS`) they are left out of the config hash; the
    native-estimator ones are refused for the local-learner methods.

    :param experiment: the experiment the run belongs to (not part of the config hash)
    :param group: the curve it belongs to, e.g. ``"fedpg-ap"`` or ``"t2.5-3.0"`` (not hashed)
    :param label: legend label (not hashed)
    :param budget: the budget's name (not hashed: the numbers above are)
    :param checkpoint_every: epochs between checkpoints (not hashed for the native methods: resuming
        is exact; hashed for the local-learner methods, see :meth:`fingerprint`)
    """

    method: str
    seed: int = 0
    total_traces: int = 30_000
    thresholds: tuple[float, float] = PAPER_THRESHOLDS
    threshold_mode: str = "absolute"
    e0: int = PAPER_E0
    n_hotspots: int = 5
    federation_seed: int = 0
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    net_arch: tuple[int, ...] = (1024, 512, 256)
    local_batch: tuple[int, int] = (60, 70)
    master_batch: int = 32
    learning_rate: float = 1e-3
    gamma: float = 0.99
    local_learner_kwargs: dict[str, Any] = field(default_factory=dict)
    local_learner_n_envs: int = 1
    output_activation: str | None = None
    credit: str = "joint"
    local_learning_rate: float | None = None
    iw_clip: float | None = 10.0
    adam_betas: tuple[float, float] = (0.9, 0.999)
    adam_eps: float = 1e-5
    head_gain: float = 0.01
    phase_logits: str = "state"
    phase_lr_scale: float = 1.0
    element_lr_scale: float = 1.0
    lr_floor: float = 1.0
    env_id: str = "sagin"
    aggregation: str = "mean"
    faults: tuple[tuple[int, str], ...] = ()
    node_momentum: float = 0.0
    greedy_eval_every: int = 0
    greedy_eval_episodes: int = 10
    experiment: str = "train"
    group: str = ""
    label: str = ""
    budget: str = "custom"
    checkpoint_every: int = 10

    #: fields that do not change the run's numbers (left out of :meth:`config_hash`)
    PRESENTATION_FIELDS = ("experiment", "group", "label", "budget", "checkpoint_every")
    #: fields added after the first stored results, with the value those results ran with: a
    #: field at this value is left out of :meth:`fingerprint`, so stored runs keep their hash
    LATER_FIELDS: ClassVar[dict[str, Any]] = {
        "output_activation": None,
        "credit": "joint",
        "local_learning_rate": None,
        "iw_clip": 10.0,
        "adam_betas": (0.9, 0.999),
        "adam_eps": 1e-5,
        "head_gain": 0.01,
        "phase_logits": "state",
        "phase_lr_scale": 1.0,
        "element_lr_scale": 1.0,
        "lr_floor": 1.0,
        "env_id": "sagin",
        "aggregation": "mean",
        "faults": (),
        "node_momentum": 0.0,
        "greedy_eval_every": 0,
        "greedy_eval_episodes": 10,
    }
    #: of :data:`LATER_FIELDS`, those of the native GPOMDP estimator and its :class:`FedPolicy`
    #: (a stock SB3 local learner takes its settings in ``local_learner_kwargs``)
    NATIVE_FIELDS = (
        "output_activation",
        "credit",
        "local_learning_rate",
        "iw_clip",
        "adam_betas",
        "adam_eps",
        "head_gain",
        "element_lr_scale",
        "lr_floor",
    )
    #: of :data:`LATER_FIELDS`, those of FedPG's server and federation (not SVRPG's, not a local learner's)
    FEDPG_FIELDS = ("env_id", "aggregation", "faults", "node_momentum", "greedy_eval_every")

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if self.method not in METHODS:
            raise ValueError(f"unknown method {self.method!r}; valid methods: {_names(METHODS)}")
        set_(self, "seed", check_int("seed", self.seed, low=0))
        set_(self, "total_traces", check_int("total_traces", self.total_traces, low=1))
        close, far = check_pair("thresholds", self.thresholds)
        close, far = check_float("thresholds[0]", close, 0.0), check_float("thresholds[1]", far, 0.0)
        if not close < far:
            raise ValueError(f"thresholds must satisfy 0 <= sigma_close < sigma_far, got {self.thresholds!r}")
        set_(self, "thresholds", (close, far))
        check_choice("threshold_mode", self.threshold_mode, THRESHOLD_MODES, "modes")
        if (
            isinstance(self.net_arch, str | bytes)
            or not isinstance(self.net_arch, Sequence)
            or not self.net_arch
        ):
            raise ValueError(f"net_arch must be a non-empty list of layer sizes, got {self.net_arch!r}")
        set_(self, "net_arch", tuple(check_int("net_arch[i]", v, low=1) for v in self.net_arch))
        set_(self, "e0", check_int("e0", self.e0, low=0))
        if self.e0 > len(self.net_arch):
            raise ValueError(
                f"e0 must be in [0, {len(self.net_arch)}] (Z - 1 for {len(self.net_arch)} hidden layers), got {self.e0}"
            )
        set_(self, "n_hotspots", check_int("n_hotspots", self.n_hotspots, low=2))
        set_(self, "federation_seed", check_int("federation_seed", self.federation_seed, low=0))
        check_choice("env_id", self.env_id, ENV_IDS, "envs")
        if self.env_id == CARTPOLE and self.env_kwargs:
            raise ValueError(
                f"env_kwargs are SystemConfig fields of the SAGIN env: leave them empty with env_id={CARTPOLE!r}, "
                f"got {self.env_kwargs!r}"
            )
        set_(self, "env_kwargs", _check_env_kwargs(self.env_kwargs))
        set_(self, "local_batch", check_range("local_batch", self.local_batch, check_positive_int))
        set_(self, "master_batch", check_int("master_batch", self.master_batch, low=1))
        set_(self, "learning_rate", check_float("learning_rate", self.learning_rate, 0.0, low_open=True))
        gamma = check_float("gamma", self.gamma, 0.0, low_open=True)
        if gamma > 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma!r}")
        set_(self, "gamma", gamma)
        set_(self, "checkpoint_every", check_int("checkpoint_every", self.checkpoint_every, low=1))
        kwargs = self.local_learner_kwargs
        if not isinstance(kwargs, Mapping) or not all(isinstance(k, str) for k in kwargs):
            raise ValueError(f"local_learner_kwargs must be a dict of keyword arguments, got {kwargs!r}")
        if kwargs and "local_learner" not in METHODS[self.method][1]:
            raise ValueError(
                f"local_learner_kwargs apply to the local-learner methods "
                f"({', '.join(m for m in METHODS if 'local_learner' in METHODS[m][1])}) only, not {self.method!r}"
            )
        set_(self, "local_learner_kwargs", dict(sorted(kwargs.items())))
        set_(
            self, "local_learner_n_envs", check_int("local_learner_n_envs", self.local_learner_n_envs, low=1)
        )
        if self.local_learner_n_envs != 1 and not self.uses_local_learner:
            raise ValueError(
                f"local_learner_n_envs applies to the local-learner methods only, not {self.method!r}; leave it at 1"
            )
        self._check_later_fields()
        self._check_byzantine_fields()
        if not self.group:
            set_(self, "group", self.method)
        if not self.label:
            set_(self, "label", METHODS[self.method][0])

    def _check_later_fields(self) -> None:
        """Validate the estimator and head settings (:data:`LATER_FIELDS`)."""
        set_ = object.__setattr__
        check_choice("output_activation", self.output_activation, OUTPUT_ACTIVATIONS, "heads")
        check_choice("credit", self.credit, CREDITS, "credits")
        if self.local_learning_rate is not None:
            set_(
                self,
                "local_learning_rate",
                check_float("local_learning_rate", self.local_learning_rate, 0.0, 1.0, low_open=True),
            )
        if self.iw_clip is not None:
            set_(self, "iw_clip", check_float("iw_clip", self.iw_clip, 1.0))
        beta1, beta2 = check_pair("adam_betas", self.adam_betas)
        set_(
            self,
            "adam_betas",
            (
                check_float("adam_betas[0]", beta1, 0.0, 1.0, high_open=True),
                check_float("adam_betas[1]", beta2, 0.0, 1.0, high_open=True),
            ),
        )
        set_(self, "adam_eps", check_float("adam_eps", self.adam_eps, 0.0, 1.0, low_open=True))
        set_(self, "head_gain", check_float("head_gain", self.head_gain, 0.0, 100.0, low_open=True))
        check_choice("phase_logits", self.phase_logits, PHASE_LOGITS, "sources")
        scale = check_float("phase_lr_scale", self.phase_lr_scale, 0.0, 1e4, low_open=True)
        if scale != 1.0 and self.phase_logits not in PHASE_VECTORS:
            raise ValueError(
                f"phase_lr_scale={self.phase_lr_scale!r} needs phase_logits in {PHASE_VECTORS} (the state-dependent "
                "phase logits share the head's step size)"
            )
        set_(self, "phase_lr_scale", scale)
        element = check_float("element_lr_scale", self.element_lr_scale, 0.0, 1.0, low_open=True)
        if element != 1.0 and self.phase_logits != "tied":
            raise ValueError(
                f"element_lr_scale={self.element_lr_scale!r} needs phase_logits='tied' (the element offsets "
                f"of the tied phase vector), got phase_logits={self.phase_logits!r}"
            )
        set_(self, "element_lr_scale", element)
        set_(self, "lr_floor", check_float("lr_floor", self.lr_floor, 0.0, 1.0, low_open=True))
        if self.uses_local_learner:
            changed = [name for name in self.NATIVE_FIELDS if getattr(self, name) != self.LATER_FIELDS[name]]
            if changed:
                raise ValueError(
                    f"{', '.join(changed)} apply to the native GPOMDP methods only, not {self.method!r} "
                    "(a stock SB3 learner takes its settings in local_learner_kwargs, e.g. learning_rate)"
                )
        if self.method == "svrpg" and self.local_learning_rate is not None:
            raise ValueError(
                "local_learning_rate applies to the FedPG methods only: SVRPG's nodes have one step size, "
                f"learning_rate; got local_learning_rate={self.local_learning_rate!r}"
            )

    def _check_byzantine_fields(self) -> None:
        """Validate ``env_id``'s companions: ``aggregation``, ``faults``, ``node_momentum`` and the greedy evaluation."""
        set_ = object.__setattr__
        check_choice("aggregation", self.aggregation, AGGREGATION_NAMES, "rules")
        faults = self.faults
        pairs = list(faults.items()) if isinstance(faults, Mapping) else faults
        if isinstance(pairs, str | bytes) or not isinstance(pairs, Sequence):
            raise ValueError(
                f"faults must be ((node, fault name), ...) or a dict {{node: name}}, got {faults!r}"
            )
        checked = []
        for pair in pairs:
            if isinstance(pair, str | bytes) or not isinstance(pair, Sequence) or len(pair) != 2:
                raise ValueError(f"faults: each entry must be a (node, fault name) pair, got {pair!r}")
            node = check_int("faults node", pair[0], low=0, high=self.n_hotspots - 1)
            checked.append((node, check_choice("faults name", pair[1], FAULT_NAMES, "faults")))
        nodes = [node for node, _ in checked]
        if len(set(nodes)) != len(nodes):
            raise ValueError(f"faults: each node can carry one fault, got nodes {nodes}")
        set_(self, "faults", tuple(sorted(checked)))
        momentum = self.node_momentum
        if isinstance(momentum, bool) or not isinstance(momentum, int | float) or not 0 <= momentum < 1:
            raise ValueError(f"node_momentum must be a number in [0, 1), got {momentum!r}")
        set_(self, "node_momentum", float(momentum))
        set_(self, "greedy_eval_every", check_int("greedy_eval_every", self.greedy_eval_every, low=0))
        set_(
            self, "greedy_eval_episodes", check_int("greedy_eval_episodes", self.greedy_eval_episodes, low=1)
        )
        if self.greedy_eval_every and self.env_id != CARTPOLE:
            raise ValueError(
                f"greedy_eval_every applies to env_id={CARTPOLE!r} only (the SAGIN runs report the total reward), "
                f"got {self.greedy_eval_every} with env_id={self.env_id!r}"
            )
        if self.method == "svrpg" or self.uses_local_learner:
            changed = [name for name in self.FEDPG_FIELDS if getattr(self, name) != self.LATER_FIELDS[name]]
            if changed:
                raise ValueError(
                    f"{', '.join(changed)} apply to the native FedPG methods (fedpg-ap, fedpg-np, fedpg-fp) only, "
                    f"not {self.method!r}"
                )

    @property
    def n_byzantine(self) -> int:
        """Number of nodes with a fault (a crash included)."""
        return len(self.faults)

    @property
    def faulty_nodes(self) -> tuple[int, ...]:
        """The nodes with a fault (a crash included), in order."""
        return tuple(sorted(node for node, _ in self.faults))

    @property
    def run_id(self) -> str:
        """Folder name of the run: ``GROUP_seedS``."""
        return f"{self.group}_seed{self.seed}"

    @property
    def method_label(self) -> str:
        """The method's name in the paper (``FedPG-AP`` ...)."""
        return METHODS[self.method][0]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict of every field (:meth:`from_dict` inverts it)."""
        out = dataclasses.asdict(self)
        for key in ("thresholds", "net_arch", "local_batch", "adam_betas"):
            out[key] = list(out[key])
        out["faults"] = [list(pair) for pair in self.faults]
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunSpec:
        """A spec from :meth:`to_dict`'s form; unknown keys are refused with the valid ones.

        :param data: field name -> value
        """
        valid = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(data) - set(valid))
        if unknown:
            raise ValueError(f"unknown run settings {unknown}; valid settings: {', '.join(valid)}")
        values = dict(data)
        for key in ("thresholds", "net_arch", "local_batch", "adam_betas"):
            if key in values and isinstance(values[key], list):
                values[key] = tuple(values[key])
        if isinstance(values.get("faults"), list):
            values["faults"] = tuple(tuple(pair) for pair in values["faults"])
        return cls(**values)

    @property
    def uses_local_learner(self) -> bool:
        """Whether the method trains stock SB3 learners on the nodes (``ppo-local``, ``a2c-local``)."""
        return "local_learner" in METHODS[self.method][1]

    def fingerprint(self) -> dict[str, Any]:
        """What changes the run's numbers, with :data:`CONFIG_VERSION`.

        ``checkpoint_every`` is part of it for the local-learner methods only: their runs train in
        one ``learn()`` call per checkpoint interval, and a learner restarts its episodes at every
        ``learn()`` (see :mod:`sb3_fed.local_learners`), so the interval shapes the run.
        """
        hidden = [
            f for f in self.PRESENTATION_FIELDS if not (f == "checkpoint_every" and self.uses_local_learner)
        ]
        if not self.uses_local_learner:
            hidden.append("local_learner_n_envs")  # always 1; keeps the hashes of earlier native runs
        # the later fields at the value every earlier run had: left out, so those runs keep their hash
        hidden += [name for name, value in self.LATER_FIELDS.items() if getattr(self, name) == value]
        out = {k: v for k, v in self.to_dict().items() if k not in hidden}
        out["config_version"] = CONFIG_VERSION
        return out

    def config_hash(self) -> str:
        """Short SHA-256 of :meth:`fingerprint` (canonical JSON)."""
        text = json.dumps(self.fingerprint(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def replace(self, **changes: Any) -> RunSpec:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_budget(cls, method: str, budget: str | Budget = "paper", **changes: Any) -> RunSpec:
        """A run of ``method`` at a budget's problem size; ``changes`` override any field.

        :param method: one of :data:`METHODS`
        :param budget: one of :data:`BUDGETS`
        """
        budget = get_budget(budget)
        values: dict[str, Any] = dict(
            method=method,
            total_traces=budget.total_traces,
            n_hotspots=budget.n_hotspots,
            env_kwargs=dict(budget.env_kwargs),
            net_arch=budget.net_arch,
            local_batch=budget.local_batch,
            master_batch=budget.master_batch,
            learning_rate=budget.learning_rate,
            budget=budget.name,
            checkpoint_every=budget.checkpoint_every,
        )
        values.update(changes)
        learner = METHODS[method][1].get("local_learner") if method in METHODS else None
        if learner is not None and "local_learner_kwargs" not in changes:
            values["local_learner_kwargs"] = budget.learner_kwargs(learner, values.get("gamma", 0.99))
        if learner is not None and "local_learner_n_envs" not in changes:
            values["local_learner_n_envs"] = budget.learner_envs
        return cls(**values)


@dataclass(frozen=True)
class Group:
    """
    One curve of an experiment: a method and its settings, run once per seed.

    :param group: identifier (run folders are ``GROUP_seedS``)
    :param label: legend label (a ``{thresholds}`` field is filled with the pair in use)
    :param method: one of :data:`METHODS`
    :param thresholds: the paper's (absolute) pair; mapped by :data:`RELATIVE_THRESHOLDS` in relative mode
    :param e0: initial partition
    :param env_id: ``"sagin"`` (the budget's federation) or ``"CartPole-v1"`` (FedPG-BR's setting,
        :data:`CARTPOLE_SETTINGS`, at the budget's ``cartpole_*`` sizes)
    :param aggregation: the server's rule (:attr:`RunSpec.aggregation`)
    :param faults: ``((node, fault name), ...)`` (:attr:`RunSpec.faults`)
    :param node_momentum: the nodes' momentum (:attr:`RunSpec.node_momentum`)
    :param n_nodes: N of its runs (None: the budget's ``n_hotspots``, or 10 on CartPole)
    """

    group: str
    label: str
    method: str
    thresholds: tuple[float, float] = PAPER_THRESHOLDS
    e0: int = PAPER_E0
    env_id: str = "sagin"
    aggregation: str = "mean"
    faults: tuple[tuple[int, str], ...] = ()
    node_momentum: float = 0.0
    n_nodes: int | None = None

    def spec_fields(self, budget: Budget) -> dict[str, Any]:
        """The :class:`RunSpec` fields this group sets beyond its method, threshold pair and e0."""
        out: dict[str, Any] = {}
        if self.env_id == CARTPOLE:
            out.update(CARTPOLE_SETTINGS, env_id=CARTPOLE)
            out["total_traces"] = budget.cartpole_traces_per_node * (out["n_hotspots"] + 1)
            out["greedy_eval_every"] = budget.cartpole_eval_every
            out["greedy_eval_episodes"] = budget.cartpole_eval_episodes
        if self.n_nodes is not None:
            out["n_hotspots"] = self.n_nodes
        if self.aggregation != "mean":
            out["aggregation"] = self.aggregation
        if self.faults:
            out["faults"] = self.faults
        if self.node_momentum:
            out["node_momentum"] = self.node_momentum
        return out

    def n_seeds(self, budget: Budget, byzantine: bool = False) -> int:
        """The budget's default number of seeds for this group (CartPole and Byzantine SAGIN runs have their own)."""
        if self.env_id == CARTPOLE:
            return budget.cartpole_seeds
        if byzantine and budget.byzantine_sagin_seeds is not None:
            return budget.byzantine_sagin_seeds
        return budget.n_seeds

    def thresholds_for(self, threshold_mode: str) -> tuple[float, float]:
        """The pair used in ``threshold_mode`` (the paper's pair, or its relative counterpart)."""
        if threshold_mode == "absolute":
            return self.thresholds
        if threshold_mode == "relative":
            return RELATIVE_THRESHOLDS[tuple(self.thresholds)]
        raise ValueError(
            f"unknown threshold_mode {threshold_mode!r}; valid modes: {', '.join(THRESHOLD_MODES)}"
        )


@dataclass(frozen=True)
class Experiment:
    """
    One experiment of the paper: its groups, the figures they feed, and how it runs.

    :param name: key in :data:`EXPERIMENTS`
    :param title: one line
    :param figures: the paper's figures and tables it reproduces
    :param groups: the curves (empty for experiments without training)
    :param kind: ``"training"`` (groups x seeds), ``"validation"`` (Sec. V.D on ``source``'s
        median runs) or ``"system"`` (env statistics, no training)
    :param source: the training experiment a validation reads
    :param threshold_mode: the mode its runs use when none is asked for (``threshold_mode=None``):
        ``"absolute"`` (the paper's), or ``"relative"`` where distances have another scale
    """

    name: str
    title: str
    figures: tuple[str, ...]
    groups: tuple[Group, ...] = ()
    kind: str = "training"
    source: str | None = None
    threshold_mode: str = "absolute"

    def mode(self, threshold_mode: str | None = None) -> str:
        """``threshold_mode``, or the experiment's own when None."""
        return self.threshold_mode if threshold_mode is None else threshold_mode

    def folder(self, threshold_mode: str | None = None) -> str:
        """Results folder name: ``NAME`` (absolute thresholds) or ``NAME-relative``.

        :param threshold_mode: ``"absolute"``, ``"relative"`` or None (the experiment's own)
        """
        threshold_mode = self.mode(threshold_mode)
        check_choice("threshold_mode", threshold_mode, THRESHOLD_MODES, "modes")
        if self.kind == "system" or threshold_mode == "absolute":
            return self.name
        return f"{self.name}-relative"

    def runs(
        self,
        budget: str | Budget = "quick",
        seeds: int | Sequence[int] | None = None,
        threshold_mode: str | None = None,
        settings: Mapping[str, Mapping[str, Any]] | None = None,
    ) -> list[RunSpec]:
        """The runs of this experiment (groups x seeds), in group order then seed order.

        :param budget: one of :data:`BUDGETS`
        :param seeds: a number of seeds (0 .. n - 1), explicit seeds, or None for the budget's
        :param threshold_mode: ``"absolute"`` (the paper's pairs), ``"relative"``, or None (the
            experiment's own, :attr:`threshold_mode`)
        :param settings: method -> :class:`RunSpec` fields that replace the budget's for its runs
            (a hyperparameter file's entries, :func:`sb3_fed.experiments.hparams.spec_settings`);
            None or a missing method: the budget's settings
        """
        settings = settings or {}
        threshold_mode = self.mode(threshold_mode)
        budget = get_budget(budget)
        specs = []
        for group in self.groups:
            thresholds = group.thresholds_for(threshold_mode)
            label = group.label.format(thresholds=f"({thresholds[0]:g}, {thresholds[1]:g})")
            group_seeds = group.n_seeds(budget, self.name == "byzantine") if seeds is None else seeds
            fields = group.spec_fields(budget)
            e0 = fields.pop("e0", group.e0)
            # CartPole runs take FedPG-BR's settings, not a hyperparameter file's
            method_settings = {} if group.env_id == CARTPOLE else dict(settings.get(group.method, {}))
            for seed in seed_values(group_seeds):
                specs.append(
                    RunSpec.from_budget(
                        group.method,
                        budget,
                        **{**method_settings, **fields},
                        seed=seed,
                        thresholds=thresholds,
                        threshold_mode=threshold_mode,
                        e0=e0,
                        experiment=self.name,
                        group=group.group,
                        label=label,
                    )
                )
        return specs

    def manifest(self, budget: str | Budget, threshold_mode: str | None = None) -> dict[str, Any]:
        """What the results folder records about the experiment (and checks on reuse)."""
        threshold_mode = self.mode(threshold_mode)
        budget = get_budget(budget)
        groups = []
        for group in self.groups:
            spec = self.runs(budget, [0], threshold_mode)[len(groups)]
            entry = {
                "group": group.group,
                "label": spec.label,
                "method": group.method,
                "thresholds": list(spec.thresholds),
                "paper_thresholds": list(group.thresholds),
                "e0": group.e0,
            }
            # only where set: the manifests of the experiments before these fields stay as stored
            if group.env_id != "sagin":
                entry.update(env_id=group.env_id, total_traces=spec.total_traces)
            if group.n_nodes is not None:
                entry["n_nodes"] = group.n_nodes
            if group.aggregation != "mean":
                entry["aggregation"] = group.aggregation
            if group.faults:
                entry["faults"] = [list(pair) for pair in group.faults]
            if group.node_momentum:
                entry["node_momentum"] = group.node_momentum
            groups.append(entry)
        return {
            "config_version": CONFIG_VERSION,
            "experiment": self.name,
            "kind": self.kind,
            "title": self.title,
            "figures": list(self.figures),
            "budget": budget.name,
            "threshold_mode": threshold_mode if self.kind != "system" else "absolute",
            "total_traces": budget.total_traces,
            "early_traces": budget.early_traces,
            "final_traces": budget.final_traces,
            "source": self.source,
            "groups": groups,
        }


def seed_values(seeds: int | Sequence[int]) -> list[int]:
    """``n`` -> [0, ..., n - 1]; a sequence of seeds is checked and kept.

    :param seeds: a number of seeds (>= 1) or the seeds
    """
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        return list(range(check_int("seeds", seeds, low=1)))
    values = [check_int("seed", s, low=0) for s in seeds]
    if not values or len(set(values)) != len(values):
        raise ValueError(f"seeds must be distinct non-negative integers, got {list(seeds)!r}")
    return values


def _threshold_group(pair: tuple[float, float]) -> Group:
    return Group(f"t{pair[0]:.1f}-{pair[1]:.1f}", "{thresholds}", "fedpg-ap", thresholds=pair)


#: the attacks of ``byzantine``: FedPG-BR's three (random noise, random action, sign flipping)
#: and its attack on its own filter
BYZANTINE_ATTACKS = ("sign_flip", "random_noise", "random_action", "fedpg_attack")
#: the rules of ``byzantine``'s CartPole part: the mean and every robust rule
BYZANTINE_CARTPOLE_RULES = (
    "mean",
    "fedpg_br",
    "multi_krum",
    "krum",
    "median",
    "trimmed_mean",
    "geometric_median",
    "centered_clip",
)
#: the attacks of its SAGIN part, 1 faulty node: FedPG-BR's attack is replaced by "a little is
#: enough", since with a single colluder FedPG-BR's attack (m + 1.5 d_max r over the colluders' own
#: gradients, d_max = 0) sends the node's true gradient
BYZANTINE_SAGIN_ATTACKS = ("sign_flip", "random_noise", "random_action", "little_is_enough")
#: the rules of its SAGIN part: the mean and the two rules that reached 450 in the CartPole pilot,
#: with the coordinate-wise median as the cheap baseline; centered clipping was added once the first
#: sign-flip runs showed the selecting rules keep the attacker (its hotspots' honest gradients differ),
#: and bucketing (over centered clipping) once no rule kept 90 % under sign flipping: it is built for
#: nodes whose honest gradients differ; then Multi-Krum on the nodes' records of scores (history_krum),
#: once the runs showed the flipper farthest from the median node in most epochs but not all; then
#: SignGuard (sign_guard), once "a little is enough" was seen to send far fewer positive coordinates
#: than any honest node
BYZANTINE_SAGIN_RULES = (
    "mean",
    "fedpg_br",
    "multi_krum",
    "median",
    "centered_clip",
    "bucketing",
    "history_krum",
    "sign_guard",
)
#: the SAGIN rules run once more with node momentum (group rule ``momentum_RULE``), added once no
#: rule kept 90 % under sign flipping or "a little is enough": centered clipping, the pairing of
#: Karimireddy et al. (2021), at their beta (:data:`BYZANTINE_NODE_MOMENTUM`, not tuned here)
BYZANTINE_SAGIN_MOMENTUM_RULES = ("centered_clip",)
BYZANTINE_NODE_MOMENTUM = 0.9
#: the SAGIN part's reference of a perfect filter: node 0 sends nothing (``crash``) and the mean
#: aggregates the four honest nodes, so no rule that only drops or down-weights node 0 can do better
BYZANTINE_SAGIN_SILENT = Group(
    "sagin-crash-mean",
    "mean, node 0 silent (a perfect filter)",
    "fedpg-ap",
    aggregation="mean",
    faults=((0, "crash"),),
    n_nodes=5,
)
#: the faulty nodes: 3 of FedPG-BR's 10 agents (nodes 0-2, the pilot's), 1 of the SAGIN hotspots (node 0)
BYZANTINE_CARTPOLE_NODES = (0, 1, 2)
BYZANTINE_SAGIN_NODES = (0,)


def _byzantine_groups() -> tuple[Group, ...]:
    """CartPole: no attack and each attack x every rule; SAGIN: the same with the SAGIN rules, then
    with the momentum rules (node momentum, :data:`BYZANTINE_NODE_MOMENTUM`).

    Group ids are ``ENV-ATTACK-RULE`` (``ATTACK`` is ``none`` without faults, ``RULE`` is
    ``momentum_RULE`` with node momentum), e.g. ``cartpole-sign_flip-fedpg_br``, ``sagin-none-mean``
    or ``sagin-sign_flip-momentum_centered_clip``; last, :data:`BYZANTINE_SAGIN_SILENT`.
    """
    groups = []
    for env, env_id, method, rules, momentum_rules, nodes, attacks in (
        (
            "cartpole",
            CARTPOLE,
            "fedpg-np",
            BYZANTINE_CARTPOLE_RULES,
            (),
            BYZANTINE_CARTPOLE_NODES,
            BYZANTINE_ATTACKS,
        ),
        (
            "sagin",
            "sagin",
            "fedpg-ap",
            BYZANTINE_SAGIN_RULES,
            BYZANTINE_SAGIN_MOMENTUM_RULES,
            BYZANTINE_SAGIN_NODES,
            BYZANTINE_SAGIN_ATTACKS,
        ),
    ):
        for attack in ("none", *attacks):
            faults = () if attack == "none" else tuple((node, attack) for node in nodes)
            where = f"({attack})" if attack != "none" else "(no attack)"
            variants = [(rule, rule, 0.0) for rule in rules]
            variants += [(f"momentum_{rule}", rule, BYZANTINE_NODE_MOMENTUM) for rule in momentum_rules]
            for name, rule, momentum in variants:
                label = f"{rule}, node momentum {momentum:g} {where}" if momentum else f"{rule} {where}"
                groups.append(
                    Group(
                        f"{env}-{attack}-{name}",
                        label,
                        method,
                        env_id=env_id,
                        aggregation=rule,
                        faults=faults,
                        node_momentum=momentum,
                        n_nodes=10 if env == "cartpole" else 5,
                    )
                )
    groups.append(BYZANTINE_SAGIN_SILENT)
    return tuple(groups)


EXPERIMENTS: dict[str, Experiment] = {
    "training_comparison": Experiment(
        name="training_comparison",
        title="FedPG-AP vs FedPG-NP, FedPG-FP and SVRPG, (2.5, 3.0), e0 = 1",
        figures=("Fig. 5", "Fig. 6", "Fig. 7", "Fig. 8"),
        groups=tuple(Group(m, METHODS[m][0], m) for m in ("fedpg-ap", "fedpg-np", "fedpg-fp", "svrpg")),
    ),
    "thresholds": Experiment(
        name="thresholds",
        title="FedPG-AP with the five threshold pairs of Table II, e0 = 1",
        figures=("Table II", "Fig. 9", "Fig. 10"),
        groups=tuple(_threshold_group(pair) for pair in PAPER_THRESHOLD_PAIRS),
    ),
    "initial_partition": Experiment(
        name="initial_partition",
        title="FedPG-AP with initial partition e0 in {0, 1, 2}, (2.5, 3.0)",
        figures=("Fig. 11", "Fig. 12"),
        groups=tuple(Group(f"e0-{e0}", f"e0 = {e0}", "fedpg-ap", e0=e0) for e0 in (0, 1, 2)),
    ),
    "validation": Experiment(
        name="validation",
        title="median run's policies of each method, 100 fresh environments per node; reference policies as bounds",
        figures=("Fig. 13", "Fig. 14"),
        kind="validation",
        source="training_comparison",
    ),
    "local_learners": Experiment(
        name="local_learners",
        title="FedPG-AP with GPOMDP, PPO and A2C as the local learner (relative thresholds by default: "
        "pseudo-gradients have their own scale)",
        figures=("notebook 06",),
        threshold_mode="relative",
        groups=(
            Group("fedpg-ap", "GPOMDP (FedPG-AP)", "fedpg-ap"),
            Group("ppo-local", "PPO local", "ppo-local"),
            Group("a2c-local", "A2C local", "a2c-local"),
        ),
    ),
    "system_model": Experiment(
        name="system_model",
        title="system model: geometry, orbit and handover, FAS correlation, FAS vs non-FAS rates, both link budgets",
        figures=("Fig. 2", "Fig. 3"),
        kind="system",
    ),
    "byzantine": Experiment(
        name="byzantine",
        title="Byzantine nodes: CartPole in FedPG-BR's setting (10 nodes, 0 or 3 Byzantine) and the SAGIN "
        "federation (1 of 5 faulty), each attack, mean vs robust aggregation",
        figures=("notebook 08", "FedPG-BR Fig. 2"),
        groups=_byzantine_groups(),
    ),
}


#: figure name -> (what it shows of the paper, the experiment it reads), in the paper's order.
#: :data:`sb3_fed.experiments.figures.FIGURES` binds a plotting function to each; the names live
#: here so that ``sagin-fed --help`` lists them without importing matplotlib.
FIGURE_INDEX: dict[str, tuple[str, str]] = {
    "fig2-3": ("Figs. 2-3: system model", "system_model"),
    "fig5": ("Fig. 5: total reward, mean +- std of the 4 methods", "training_comparison"),
    "fig6": ("Fig. 6: total reward, median vs worst run", "training_comparison"),
    "fig7": ("Fig. 7: loss, median vs worst run", "training_comparison"),
    "fig8": ("Fig. 8: early loss slope vs final loss std", "training_comparison"),
    "table2": ("Table II: threshold pairs and buffer areas", "thresholds"),
    "fig9": ("Fig. 9: total reward of the threshold pairs", "thresholds"),
    "fig10": ("Fig. 10: gradient distance of the threshold pairs", "thresholds"),
    "fig11": ("Fig. 11: total reward for e0 in {0, 1, 2}", "initial_partition"),
    "fig12": ("Fig. 12: gradient distance for e0 in {0, 1, 2}", "initial_partition"),
    "fig13": ("Fig. 13: validation rate over time", "validation"),
    "fig14": ("Fig. 14: CV vs SD of the validation", "validation"),
    "local_learners": ("notebook 06: GPOMDP vs PPO vs A2C as local learner", "local_learners"),
    "byzantine_cartpole": (
        "notebook 08: CartPole greedy return vs traces per node, one panel per attack, one curve per rule",
        "byzantine",
    ),
    "byzantine_sagin": ("notebook 08: SAGIN total reward, 1 of 5 faulty, one panel per attack", "byzantine"),
}


def get_experiment(name: str | Experiment) -> Experiment:
    """The experiment called ``name``; an unknown name lists the valid ones.

    :param name: one of :data:`EXPERIMENTS`
    """
    if isinstance(name, Experiment):
        return name
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; valid experiments: {_names(EXPERIMENTS)}")
    return EXPERIMENTS[name]


def buffer_area(thresholds: tuple[float, float]) -> float:
    """Table II's buffer area A = pi (sigma_far^2 - sigma_close^2).

    :param thresholds: (sigma_close, sigma_far)
    """
    close, far = thresholds
    return math.pi * (far**2 - close**2)


__all__ = [
    "AGGREGATION_NAMES",
    "BUDGETS",
    "BYZANTINE_ATTACKS",
    "CARTPOLE",
    "CARTPOLE_SETTINGS",
    "CONFIG_VERSION",
    "CREDITS",
    "ENV_IDS",
    "EXPERIMENTS",
    "FAULT_NAMES",
    "FIGURE_INDEX",
    "METHODS",
    "OUTPUT_ACTIVATIONS",
    "PAPER_THRESHOLD_PAIRS",
    "PHASE_LOGITS",
    "RELATIVE_THRESHOLDS",
    "THRESHOLD_MODES",
    "Budget",
    "Experiment",
    "Group",
    "RunSpec",
    "buffer_area",
    "get_budget",
    "get_experiment",
    "seed_values",
]
