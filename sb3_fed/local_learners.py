"""Stock SB3 on-policy algorithms as FedPG's local learners (docs/design.md sec. 4.1).

``FedPG(policy, env, local_learner=PPO, local_learner_kwargs={...})`` gives every node its own
instance of that algorithm (PPO, A2C, sb3-contrib's TRPO, or any ``OnPolicyAlgorithm``
subclass) on its own env. One federated round (epoch c) then reads

====================================  ==========================================================
Algorithm 1 (native FedPG)            with a local learner
====================================  ==========================================================
lines 4-8  layer-wise composition     the same: node n's learner policy keeps its layers z < e_n
lines 9-11 B traces, GPOMDP mu_n      ``learner.collect_rollouts`` + ``learner.train`` (its own
                                      rollout of ``n_steps``, its own optimizer and losses), then
                                      the pseudo-gradient mu_n = theta_before - theta_after
line 12  Alg. 2 (AP)                  the same, on the pseudo-gradients
line 13  mu = mean_n mu_n             the same (``aggregation``)
lines 14-20 master                    one server step theta <- theta - eta_s mu (``master=None``);
                                      with eta_s = 1 (default) the shared layers become the mean
                                      of the nodes' trained layers, i.e. FedAvg
====================================  ==========================================================

mu_n = theta_before - theta_after has the sign of a loss gradient (a descent step moves the
parameters along minus the gradient), so the federation treats it exactly like the native mu_n.

Layer map of an SB3 ``ActorCriticPolicy`` (:func:`actor_critic_layer_map`):

=================================================  ================================================
parameters                                         layer
=================================================  ================================================
``features_extractor`` (shared, or the actor's)    z = 0, with the first hidden layer
``mlp_extractor.policy_net`` Linear k              z = k (an activation with parameters joins the
                                                   Linear before it)
``action_net``, ``log_std`` and a phase vector     z = Z - 1, the head (always global)
(``phase_logits``, ``phase_shared_logits``)
``mlp_extractor.value_net``, ``value_net``,        local: never aggregated, each node keeps its own
``vf_features_extractor``                          critic
=================================================  ================================================

A policy with ``layer_groups()`` (a :class:`~sb3_fed.fedpg.policies.FedPolicy`) uses its own
partition. ``FedPG(layer_map=...)`` overrides either: a list of Z lists of parameter names or
module prefixes (``"mlp_extractor.policy_net.0"`` takes its weight and bias), or a callable
``policy -> that list``; parameters that no entry names are local.

Randomness. Node n has its own ``numpy`` generator seeded from ``SeedSequence(seed, spawn_key=(n,))``
(saved with the model). Each call of the learner's ``collect_rollouts`` and ``train`` runs with
the torch, numpy and ``random`` global generators seeded from it (and restored afterwards),
and the env reset at the start of each ``learn()`` is seeded from it too. A node's run thus
depends only on its own generator, env and parameters, and ``load()`` then ``learn()`` continues
exactly as ``learn()`` on the original model would have.

Episodes run across rounds, as in the learner's own ``learn()``; each ``learn()`` call starts
them afresh (the env reset above).

Node envs (:func:`learner_vec_env`): one copy per node by default; ``FedPG(local_learner_n_envs=B)``
gives each learner B copies, natively batched on a federation (one ``SAGINVectorEnv`` behind
:class:`~sb3_fed.common.vec_env.BatchedVecEnv`), so a rollout's policy forward passes serve all
B copies at once.

Logging: each learner's logger forwards into FedPG's, under the prefix ``node_{n}/``
(``node_0/train/loss``, ``node_0/train/approx_kl`` ...), dumped once per epoch with FedPG's keys.
"""

from __future__ import annotations

import copy
import inspect
import random
import warnings
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor
from torch import nn

from sb3_fed.common.hybrid_policy import HybridActorCriticPolicy
from sb3_fed.common.vec_env import BatchedVecEnv
from sb3_fed.distributions import PHASE_PARAMETERS
from sb3_fed.estimators import check_finite
from sb3_fed.fedpg.policies import FedPolicy
from sb3_fed.local_round import EpochPlan, LocalEstimator, LocalRound, NodeTask
from sb3_fed.rollout import FederatedVecEnv, _single_env, is_federation

#: policy names FedPG accepts for a local learner besides the learner's own ``policy_aliases``
LEARNER_POLICY_ALIASES: dict[str, type[BasePolicy]] = {"HybridMlpPolicy": HybridActorCriticPolicy}

#: learner arguments FedPG sets itself (``policy_kwargs`` is FedPG's own argument)
RESERVED_LEARNER_KWARGS = (
    "policy",
    "env",
    "policy_kwargs",
    "seed",
    "device",
    "verbose",
    "tensorboard_log",
    "_init_setup_model",
)

#: logged learner keys read as the node's local loss, in order of preference (sign, key)
LOSS_KEYS = (
    (1.0, "train/loss"),  # PPO: the total loss of the last minibatch
    (1.0, "train/policy_loss"),  # A2C
    (-1.0, "train/policy_objective"),  # TRPO: the surrogate objective
    (1.0, "train/policy_gradient_loss"),
)


# --- arguments --------------------------------------------------------------------------------


def check_local_learner(local_learner: Any, local_learner_kwargs: Any) -> dict[str, Any]:
    """
    Validate ``FedPG(local_learner=..., local_learner_kwargs=...)``.

    :param local_learner: An ``OnPolicyAlgorithm`` subclass (the class, not an instance).
    :param local_learner_kwargs: Keyword arguments of its constructor, or None.
    :return: A copy of the keyword arguments.
    """
    if not (isinstance(local_learner, type) and issubclass(local_learner, OnPolicyAlgorithm)):
        kind = "an instance" if isinstance(local_learner, BaseAlgorithm) else repr(local_learner)
        if isinstance(local_learner, type) and issubclass(local_learner, BaseAlgorithm):
            kind = f"{local_learner.__name__}, an off-policy algorithm"
        raise TypeError(
            "local_learner must be an SB3 OnPolicyAlgorithm subclass (the class, e.g. PPO, A2C, "
            f"sb3_contrib.TRPO or your own), got {kind}"
        )
    if local_learner_kwargs is None:
        return {}
    if not isinstance(local_learner_kwargs, dict):
        raise TypeError(
            f"local_learner_kwargs must be a dict or None, got {type(local_learner_kwargs).__name__}"
        )
    name = local_learner.__name__
    reserved = sorted(set(local_learner_kwargs) & set(RESERVED_LEARNER_KWARGS))
    if reserved:
        raise ValueError(
            f"local_learner_kwargs: {reserved} are set by FedPG (pass policy and policy_kwargs, seed, device, "
            f"verbose and tensorboard_log to FedPG itself), got them for {name}"
        )
    parameters = inspect.signature(local_learner.__init__).parameters
    takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values())
    unknown = sorted(set(local_learner_kwargs) - set(parameters))
    if unknown and not takes_any:
        accepted = sorted(set(parameters) - {"self", *RESERVED_LEARNER_KWARGS})
        raise ValueError(f"local_learner_kwargs: {name} does not take {unknown}; it takes {accepted}")
    return dict(local_learner_kwargs)


def resolve_learner_policy(local_learner: type[OnPolicyAlgorithm], policy: Any) -> type[BasePolicy]:
    """
    The policy class of the local learners: ``policy`` through the learner's ``policy_aliases``
    (``"MlpPolicy"`` is SB3's ``ActorCriticPolicy`` for PPO), then :data:`LEARNER_POLICY_ALIASES`
    (``"HybridMlpPolicy"`` is :class:`~sb3_fed.common.hybrid_policy.HybridActorCriticPolicy`).

    :param local_learner: The learner class.
    :param policy: A policy name or class.
    :return: The policy class.
    """
    if isinstance(policy, str):
        aliases = {**LEARNER_POLICY_ALIASES, **getattr(local_learner, "policy_aliases", {})}
        if policy not in aliases:
            raise ValueError(
                f"policy: {local_learner.__name__} has no policy {policy!r}; names: {sorted(aliases)}, or pass a class"
            )
        return aliases[policy]
    if isinstance(policy, type) and issubclass(policy, BasePolicy):
        return policy
    raise ValueError(f"policy must be a policy name or a BasePolicy subclass, got {policy!r}")


def master_fallback(
    master: str | None, policy_class: type[BasePolicy], local_learner: type[OnPolicyAlgorithm]
) -> str | None:
    """
    The master FedPG runs with a local learner: SVRPG needs the likelihoods of its own policy
    (a :class:`~sb3_fed.fedpg.policies.FedPolicy`); with any other policy class (every stock SB3
    policy) it falls back to ``master=None`` and warns.

    :param master: The requested master.
    :param policy_class: The learners' (and the global model's) policy class.
    :param local_learner: The learner class (named in the warning).
    :return: The master to use.
    """
    if master is None or issubclass(policy_class, FedPolicy):
        return master
    warnings.warn(
        f"FedPG: the SVRPG master needs the likelihoods of its own policy (a FedPolicy), but the local "
        f"learner {local_learner.__name__} uses {policy_class.__name__}; falling back to master=None: the "
        "layer-wise mean of the nodes' pseudo-gradients is applied with server_learning_rate. "
        "Pass master=None to silence this warning.",
        UserWarning,
        stacklevel=3,
    )
    return None


def complete_policy_kwargs(
    policy_class: type[BasePolicy], policy_kwargs: dict[str, Any] | None, env: FederatedVecEnv | None
) -> dict[str, Any] | None:
    """
    Fill in ``phase_levels`` of a :class:`HybridActorCriticPolicy` from the env
    (``FlattenHybridAction.phase_levels``) when it is not given.

    :param policy_class: The learners' policy class.
    :param policy_kwargs: FedPG's ``policy_kwargs``.
    :param env: The federation.
    :return: The keyword arguments of the policy.
    """
    if not issubclass(policy_class, HybridActorCriticPolicy) or env is None:
        return policy_kwargs
    if policy_kwargs is not None and "phase_levels" in policy_kwargs:
        return policy_kwargs
    try:
        levels = env.get_attr("phase_levels")[0]
    except AttributeError:
        return policy_kwargs  # the policy raises its own clear error
    return {**(policy_kwargs or {}), "phase_levels": int(levels)}


# --- layer map ----------------------------------------------------------------------------------


@dataclass
class LayerMap:
    """
    Which parameters form the layers z = 0..Z-1 of the partition, and which stay local.

    :param groups: Parameter names of each layer z (the last one: the head, always global).
    :param local: Names of the parameters that are never aggregated (each node keeps its own).
    :param names: Every parameter name, in ``named_parameters()`` order.
    """

    groups: list[list[str]]
    local: list[str]
    names: list[str]

    @property
    def n_layers(self) -> int:
        """Z."""
        return len(self.groups)

    @property
    def federated(self) -> list[str]:
        """Names of the parameters in a layer, in ``named_parameters()`` order (the order of the flat vectors)."""
        local = set(self.local)
        return [name for name in self.names if name not in local]


def _owner(name: str, prefixes: Sequence[str]) -> str | None:
    """The longest of ``prefixes`` that is ``name`` or a module prefix of it."""
    matches = [p for p in prefixes if name == p or name.startswith(p + ".")]
    return max(matches, key=len) if matches else None


def actor_critic_layer_map(policy: nn.Module) -> LayerMap:
    """
    The default layer map of an SB3 ``ActorCriticPolicy`` (see the module docstring).

    :param policy: The policy.
    :return: Its layer map; ``ValueError`` if a parameter fits none of the known modules.
    """
    policy_net = policy.mlp_extractor.policy_net
    n_hidden = sum(isinstance(module, nn.Linear) for module in policy_net)
    head = n_hidden  # z of the head, Z = n_hidden + 1
    layer_of = {"features_extractor": 0, "pi_features_extractor": 0, "action_net": head, "log_std": head}
    layer_of.update(dict.fromkeys(PHASE_PARAMETERS, head))  # a phase vector is part of the head
    z = -1
    for index, module in enumerate(policy_net):
        z += isinstance(module, nn.Linear)
        layer_of[f"mlp_extractor.policy_net.{index}"] = max(z, 0)
    local_prefixes = ("vf_features_extractor", "mlp_extractor.value_net", "value_net")

    names = [name for name, _ in policy.named_parameters()]
    groups: list[list[str]] = [[] for _ in range(head + 1)]
    local = []
    for name in names:
        owner = _owner(name, list(layer_of))
        if owner is not None:
            groups[layer_of[owner]].append(name)
        elif _owner(name, local_prefixes) is not None:
            local.append(name)
        else:
            raise ValueError(
                f"layer_map: parameter {name!r} of {type(policy).__name__} is in no layer of the default map "
                "(policy net, action head, value net); pass FedPG(layer_map=...)"
            )
    return LayerMap(groups, local, names)


def make_layer_map(policy: nn.Module, layer_map: Any = None) -> LayerMap:
    """
    The layer map of the learners' policy: ``layer_map`` if given, else the policy's own
    ``layer_groups()`` (FedPolicy), else :func:`actor_critic_layer_map`.

    :param policy: A learner's policy.
    :param layer_map: None, a list of Z lists of parameter names / module prefixes, or a callable
        ``policy -> such a list``. Parameters named by no entry are local.
    :return: The validated map.
    """
    names = [name for name, _ in policy.named_parameters()]
    if layer_map is None:
        if hasattr(policy, "layer_groups"):
            return LayerMap([list(group) for group in policy.layer_groups()], [], names)
        if hasattr(policy, "mlp_extractor"):
            return actor_critic_layer_map(policy)
        raise ValueError(
            f"layer_map: no default layer map for {type(policy).__name__}; pass FedPG(layer_map=[[names of layer 0], ...])"
        )
    spec = layer_map(policy) if callable(layer_map) else layer_map
    if isinstance(spec, str) or not isinstance(spec, Sequence) or len(spec) == 0:
        raise ValueError(
            f"layer_map must give a non-empty list of layers (lists of parameter names), got {spec!r}"
        )
    groups: list[list[str]] = []
    taken: dict[str, int] = {}
    for z, entries in enumerate(spec):
        if isinstance(entries, str) or not isinstance(entries, Sequence) or len(entries) == 0:
            raise ValueError(f"layer_map: layer {z} must be a non-empty list of names, got {entries!r}")
        group = []
        for entry in entries:
            matched = [name for name in names if name == entry or name.startswith(f"{entry}.")]
            if not matched:
                raise ValueError(
                    f"layer_map: {entry!r} (layer {z}) names no parameter of {type(policy).__name__}; "
                    f"parameters: {names}"
                )
            for name in matched:
                if name in taken:
                    raise ValueError(f"layer_map: parameter {name!r} is in layers {taken[name]} and {z}")
                taken[name] = z
                group.append(name)
        groups.append([name for name in names if name in set(group)])
    local = [name for name in names if name not in taken]
    return LayerMap(groups, local, names)


# --- envs ---------------------------------------------------------------------------------------


def node_env_fns(env: Any, n_nodes: int | None, env_kwargs: dict[str, Any] | None) -> list[Callable] | None:
    """
    One single-env factory per node, from what ``FedPG(env=...)`` accepts (the learners need
    SB3 VecEnvs, not FedPG's batched Gymnasium ones).

    :param env: A federation, a list of env ids / envs / factories, a single one (with
        ``n_nodes``) or a :class:`~sb3_fed.rollout.FederatedVecEnv` (its attached factories, if any).
    :param n_nodes: Number of nodes for a single env.
    :param env_kwargs: Keyword arguments of ``gym.make`` for env ids.
    :return: The factories, or None when ``env`` does not give them.
    """
    if env is None:
        return None
    if isinstance(env, FederatedVecEnv):
        return getattr(env, "node_env_fns", None)
    if is_federation(env):
        return [partial(env.make_env, node) for node in range(int(env.n_nodes))]
    nodes = list(env) if isinstance(env, list | tuple) else [env] * int(n_nodes or 0)
    return [partial(_single_env, node, env_kwargs) for node in nodes]


def node_vec_env_fns(env: Any) -> list[Callable[[int], gym.vector.VectorEnv]] | None:
    """
    One batched-env factory ``num_envs -> VectorEnv`` per node, when ``env`` is a federation
    (it has ``make_vec_env(n, num_envs)``, natively batched for SAGIN); else None.

    :param env: What ``FedPG(env=...)`` was given.
    :return: The factories, or None.
    """
    if isinstance(env, FederatedVecEnv):
        return getattr(env, "node_vec_env_fns", None)
    if is_federation(env):
        return [partial(env.make_vec_env, node) for node in range(int(env.n_nodes))]
    return None


def attach_node_envs(fed_env: FederatedVecEnv, env: Any, n_nodes: int | None, env_kwargs: Any) -> None:
    """Store the per-node env factories of ``env`` on ``fed_env``: single envs as
    ``fed_env.node_env_fns``, batched ones (federations only) as ``fed_env.node_vec_env_fns``."""
    if fed_env is not env:
        fed_env.node_env_fns = node_env_fns(env, n_nodes, env_kwargs)
        fed_env.node_vec_env_fns = node_vec_env_fns(env)


class _SpacesOnlyEnv(gym.Env):
    """Stands in for a node's env when a model is loaded without one (prediction only)."""

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space):
        self.observation_space = observation_space
        self.action_space = action_space

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        raise RuntimeError(
            "FedPG was loaded without an env: pass env= to FedPG.load() or call set_env() first"
        )

    def step(self, action: Any):
        raise RuntimeError(
            "FedPG was loaded without an env: pass env= to FedPG.load() or call set_env() first"
        )


def learner_vec_env(
    env_fn: Callable[[], gym.Env],
    vec_env_fn: Callable[[int], gym.vector.VectorEnv] | None = None,
    n_envs: int = 1,
) -> VecEnv:
    """
    The SB3 ``VecEnv`` a node's learner steps: ``n_envs`` copies of the node's env.

    - ``n_envs = 1``: ``DummyVecEnv([Monitor(env)])``, as SB3 builds for one env;
    - ``n_envs > 1`` and a batched factory: ``VecMonitor(BatchedVecEnv(vec_env_fn(n_envs)))``, all
      copies in one numpy step (the copies of a SAGIN node end their episodes together);
    - ``n_envs > 1`` without one: ``DummyVecEnv`` of ``n_envs`` Monitor-wrapped copies.

    :param env_fn: The node's single-env factory.
    :param vec_env_fn: The node's ``num_envs -> VectorEnv`` factory (:func:`node_vec_env_fns`), or None.
    :param n_envs: Copies of the env (``FedPG(local_learner_n_envs=...)``).
    :return: The learner's env.
    """
    # Monitor records the episodes; early resets happen at the start of every learn().
    if n_envs > 1 and vec_env_fn is not None:
        return VecMonitor(BatchedVecEnv(vec_env_fn(n_envs)))
    return DummyVecEnv([lambda: Monitor(env_fn(), allow_early_resets=True)] * n_envs)


class FlattenedFederation:
    """
    A federation whose node envs (and virtual env) act through ``FlattenHybridAction``: the hybrid
    Dict action becomes ``Box(0, 1, (2 + M,))``, which stock SB3 algorithms take.

    Other attributes are the wrapped federation's. Made by :func:`flatten_hybrid_federation`.

    :param federation: A ``sagin_envs.make_federation(...)`` result.
    """

    def __init__(self, federation: Any):
        self.federation = federation

    @property
    def n_nodes(self) -> int:
        """N."""
        return int(self.federation.n_nodes)

    @staticmethod
    def _wrap(env: gym.Env) -> gym.Env:
        from sagin_envs.wrappers import FlattenHybridAction

        return FlattenHybridAction(env)

    def make_env(self, n: int, **overrides: Any) -> gym.Env:
        """Node n's env, wrapped."""
        return self._wrap(self.federation.make_env(n, **overrides))

    def make_vec_env(self, n: int, num_envs: int, **overrides: Any) -> gym.vector.VectorEnv:
        """``num_envs`` copies of node n's env: the federation's own batched env (natively batched
        for SAGIN) in ``FlattenHybridVectorAction``."""
        from sagin_envs.wrappers import FlattenHybridVectorAction

        return FlattenHybridVectorAction(self.federation.make_vec_env(n, num_envs, **overrides))

    def __getattr__(self, name: str) -> Any:
        if name == "federation":
            raise AttributeError(name)
        value = getattr(self.federation, name)
        if name == "make_virtual_env":
            return lambda **overrides: self._wrap(value(**overrides))
        if name == "make_virtual_vec_env":
            from sagin_envs.wrappers import FlattenHybridVectorAction

            return lambda num_envs, **kw: FlattenHybridVectorAction(value(num_envs, **kw))
        return value


def flatten_hybrid_federation(federation: Any) -> FlattenedFederation:
    """
    Wrap every env of a SAGIN federation in ``sagin_envs.wrappers.FlattenHybridAction``, for
    ``FedPG(..., local_learner=PPO)`` (stock SB3 algorithms do not take the hybrid Dict action).

    :param federation: A ``sagin_envs.make_federation(...)`` result.
    :return: The same federation with Box actions.
    """
    return FlattenedFederation(federation)


# --- logging ------------------------------------------------------------------------------------


class NodeLogger(Logger):
    """
    A learner's logger: every record goes to FedPG's logger as ``{prefix}/{key}`` and is dumped
    with FedPG's epoch row; the values recorded since :meth:`clear` are kept in :attr:`recorded`.

    :param parent: Returns FedPG's current logger (it changes with every ``learn()``).
    :param prefix: ``node_{n}``.
    """

    def __init__(self, parent: Callable[[], Logger], prefix: str):
        super().__init__(folder=None, output_formats=[])
        self.parent = parent
        self.prefix = prefix
        self.recorded: dict[str, Any] = {}

    def clear(self) -> None:
        """Forget the recorded values."""
        self.recorded = {}

    def record(self, key: str, value: Any, exclude: str | tuple[str, ...] | None = None) -> None:
        self.recorded[key] = value
        self.parent().record(f"{self.prefix}/{key}", value, exclude)

    def record_mean(self, key: str, value: Any, exclude: str | tuple[str, ...] | None = None) -> None:
        self.recorded[key] = value
        self.parent().record_mean(f"{self.prefix}/{key}", value, exclude)

    def dump(self, step: int = 0) -> None:
        """Nothing: FedPG dumps its logger once per epoch."""

    def log(self, *args: Any, level: int = 20) -> None:
        self.parent().log(f"[{self.prefix}]", *args, level=level)

    def get_dir(self) -> str | None:
        return self.parent().get_dir()


# --- the adapter --------------------------------------------------------------------------------


class _RoundCallback(BaseCallback):
    """Collects the episodes a learner completes during its rollout (from ``Monitor``'s infos)."""

    def __init__(self) -> None:
        super().__init__()
        self.episodes: list[dict[str, float]] = []

    def _on_rollout_start(self) -> None:
        self.episodes = []

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            episode = info.get("episode")
            if episode is not None:
                self.episodes.append({"r": float(episode["r"]), "l": int(episode["l"])})
        return True


@dataclass
class RoundStats:
    """
    One node's rollout.

    :param n_steps: Env steps of the rollout.
    :param episodes: Episodes completed during it (``{"r": return, "l": length}``, Monitor's).
    :param total_reward: Mean return of those episodes; the previous round's value when none
        ended (rollouts shorter than an episode), NaN before the first one.
    """

    n_steps: int
    episodes: list[dict[str, float]]
    total_reward: float


@contextmanager
def _seeded_globals(rng: np.random.Generator, device: th.device) -> Iterator[None]:
    """Seed torch, numpy and ``random``'s global generators from ``rng``; restore them afterwards."""
    torch_seed, numpy_seed, python_seed = (int(s) for s in rng.integers(0, 2**31 - 1, size=3))
    # SB3's rollout buffers shuffle with numpy's legacy global generator, so that is the one to seed.
    numpy_state, python_state = np.random.get_state(), random.getstate()  # noqa: NPY002
    devices = [device] if device.type == "cuda" else []
    with th.random.fork_rng(devices=devices):
        th.manual_seed(torch_seed)
        np.random.seed(numpy_seed)  # noqa: NPY002
        random.seed(python_seed)
        try:
            yield
        finally:
            np.random.set_state(numpy_state)  # noqa: NPY002
            random.setstate(python_state)


@contextmanager
def _preserved_globals() -> Iterator[None]:
    """Leave the global generators as they were (SB3 algorithms seed them when built)."""
    numpy_state, python_state = np.random.get_state(), random.getstate()  # noqa: NPY002
    with th.random.fork_rng(devices=[]):
        try:
            yield
        finally:
            np.random.set_state(numpy_state)  # noqa: NPY002
            random.setstate(python_state)


def _node_seed(seed: int | None, node: int) -> np.random.SeedSequence | None:
    return None if seed is None else np.random.SeedSequence(seed, spawn_key=(node,))


class LocalLearners:
    """
    One SB3 ``OnPolicyAlgorithm`` per node, driven round by round by FedPG.

    The learners' policies are FedPG's ``node_policies`` (saved with the model); everything else a
    learner needs to continue (its generator, counters, last round's reward) lives in ``state``,
    a dict that FedPG saves.

    :param learner_class: The algorithm, e.g. PPO.
    :param learner_kwargs: Its keyword arguments (checked by :func:`check_local_learner`).
    :param policy_class: The policy class of every learner.
    :param policy_kwargs: The policy's keyword arguments.
    :param n_nodes: N.
    :param observation_space: The federation's observation space.
    :param action_space: The federation's action space.
    :param env_fns: One single-env factory per node, or None (spaces only: prediction).
    :param seed: The model's seed (None: fresh entropy).
    :param device: Torch device.
    :param layer_map: FedPG's ``layer_map`` argument (see :func:`make_layer_map`).
    :param state: The saved state of a loaded model, or None for a new one.
    :param logger: Returns FedPG's logger.
    :param vec_env_fns: One batched-env factory ``num_envs -> VectorEnv`` per node
        (:func:`node_vec_env_fns`), or None.
    :param n_envs: Copies of its node's env that each learner steps at once (see :func:`learner_vec_env`).
    """

    def __init__(
        self,
        learner_class: type[OnPolicyAlgorithm],
        learner_kwargs: dict[str, Any],
        policy_class: type[BasePolicy],
        policy_kwargs: dict[str, Any] | None,
        n_nodes: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        env_fns: list[Callable[[], gym.Env]] | None,
        seed: int | None,
        device: th.device,
        layer_map: Any,
        state: dict[str, Any] | None,
        logger: Callable[[], Logger],
        vec_env_fns: list[Callable[[int], gym.vector.VectorEnv]] | None = None,
        n_envs: int = 1,
    ):
        if env_fns is not None and len(env_fns) != n_nodes:
            raise ValueError(f"env: {len(env_fns)} node envs for {n_nodes} nodes")
        if vec_env_fns is not None and len(vec_env_fns) != n_nodes:
            raise ValueError(f"env: {len(vec_env_fns)} batched node envs for {n_nodes} nodes")
        self.n_envs = n_envs
        self.learner_class = learner_class
        self.learner_kwargs = check_local_learner(learner_class, learner_kwargs)
        self.policy_class = policy_class
        self.policy_kwargs = dict(policy_kwargs or {})
        self.observation_space = observation_space
        self.action_space = action_space
        self.device = device
        if state is None:
            state = {
                "rngs": [np.random.default_rng(_node_seed(seed, node)) for node in range(n_nodes)],
                "total_reward": [float("nan")] * n_nodes,
                "counters": [(0, 0)] * n_nodes,
            }
        self.state = state
        self.learners = [
            self._make_learner(node, self._node_env(node, env_fns, vec_env_fns), seed, logger)
            for node in range(n_nodes)
        ]
        for learner, (num_timesteps, n_updates) in zip(self.learners, state["counters"]):
            learner.num_timesteps, learner._n_updates = num_timesteps, n_updates
        self.layer_map = make_layer_map(self.policies[0], layer_map)
        self._callbacks = [_RoundCallback() for _ in self.learners]
        for callback, learner in zip(self._callbacks, self.learners):
            callback.init_callback(learner)
        self._before: list[dict[str, th.Tensor]] = [{} for _ in self.learners]

    def _node_env(
        self, node: int, env_fns: list[Callable] | None, vec_env_fns: list[Callable] | None
    ) -> VecEnv:
        """Node ``node``'s learner env (:func:`learner_vec_env`); spaces only without factories."""
        if env_fns is None:
            return DummyVecEnv(
                [lambda: _SpacesOnlyEnv(self.observation_space, self.action_space)] * self.n_envs
            )
        return learner_vec_env(env_fns[node], None if vec_env_fns is None else vec_env_fns[node], self.n_envs)

    def _make_learner(
        self, node: int, env: VecEnv, seed: int | None, logger: Callable[[], Logger]
    ) -> OnPolicyAlgorithm:
        sequence = _node_seed(seed, node)
        learner_seed = None if sequence is None else int(sequence.generate_state(1)[0] % 2**31)
        name = self.learner_class.__name__
        try:
            with _preserved_globals():
                learner = self.learner_class(
                    self.policy_class,
                    env,
                    policy_kwargs=copy.deepcopy(self.policy_kwargs),  # A2C edits its copy
                    seed=learner_seed,
                    device=self.device,
                    verbose=0,
                    **self.learner_kwargs,
                )
        except (AssertionError, TypeError, ValueError) as error:
            hint = ""
            if isinstance(self.action_space, spaces.Dict):
                hint = (
                    " Stock SB3 algorithms do not take the hybrid Dict action: wrap the federation with "
                    "sb3_fed.local_learners.flatten_hybrid_federation(fed) and use policy 'HybridMlpPolicy'."
                )
            raise ValueError(
                f"local_learner: could not build {name} on node {node}'s env: {error}.{hint}"
            ) from error
        for what in ("observation_space", "action_space"):
            if getattr(learner, what) != getattr(self, what):
                raise ValueError(
                    f"env: node {node}'s learner sees {what} {getattr(learner, what)}, FedPG {getattr(self, what)}"
                )
        learner.set_logger(NodeLogger(logger, f"node_{node}"))
        learner.ep_info_buffer = deque(maxlen=learner._stats_window_size)
        learner.ep_success_buffer = deque(maxlen=learner._stats_window_size)
        learner._last_obs = None
        return learner

    @property
    def policies(self) -> list[BasePolicy]:
        """The learners' policies (FedPG's ``node_policies``)."""
        return [learner.policy for learner in self.learners]

    def make_global_policy(self, learning_rate: float) -> BasePolicy:
        """
        The global model: a copy of node 0's freshly built policy (so it has exactly the learners'
        architecture) with a plain SGD optimizer, the server's. Every node then starts from it.

        :param learning_rate: The server learning rate (initial value).
        :return: The global policy.
        """
        policy = copy.deepcopy(self.policies[0])
        policy.optimizer = th.optim.SGD(policy.parameters(), lr=learning_rate)
        for node_policy in self.policies:
            node_policy.load_state_dict(policy.state_dict())
        return policy

    def set_envs(
        self,
        env_fns: list[Callable[[], gym.Env]] | None,
        vec_env_fns: list[Callable[[int], gym.vector.VectorEnv]] | None = None,
    ) -> None:
        """Give the learners new node envs (``FedPG.set_env``); their episodes start afresh."""
        if env_fns is None:
            raise ValueError(
                "env: local learners need one env per node (a federation, a list, or an id with n_nodes)"
            )
        if len(env_fns) != len(self.learners):
            raise ValueError(f"env: {len(env_fns)} node envs for {len(self.learners)} nodes")
        if vec_env_fns is not None and len(vec_env_fns) != len(self.learners):
            raise ValueError(f"env: {len(vec_env_fns)} batched node envs for {len(self.learners)} nodes")
        for node, learner in enumerate(self.learners):
            learner.set_env(self._node_env(node, env_fns, vec_env_fns))
            learner._last_obs = None

    def reseed(self, seed: int) -> None:
        """Restart every node's generator from ``seed`` (``FedPG.set_random_seed``)."""
        self.state["rngs"] = [
            np.random.default_rng(_node_seed(seed, node)) for node in range(len(self.learners))
        ]

    def start_learning(self) -> None:
        """At the start of ``learn()``: every learner resets its env before its next rollout."""
        for learner in self.learners:
            learner._last_obs = None

    # --- one round -------------------------------------------------------------------------------

    @th.no_grad()
    def _parameters(self, node: int) -> dict[str, th.Tensor]:
        params = dict(self.learners[node].policy.named_parameters())
        return {name: params[name].detach().clone() for name in self.layer_map.federated}

    def collect(self, node: int, progress_remaining: float) -> RoundStats:
        """
        Node n's ``collect_rollouts`` with its composed policy (FedPG composes it first).

        :param node: The node.
        :param progress_remaining: FedPG's, so the learner's schedules follow the federation's budget.
        :return: The rollout's statistics.
        """
        learner, callback, rng = self.learners[node], self._callbacks[node], self.state["rngs"][node]
        learner._current_progress_remaining = progress_remaining
        if learner._last_obs is None:
            learner.env.seed(int(rng.integers(0, 2**31 - 1)))
            learner._last_obs = learner.env.reset()
            learner._last_episode_starts = np.ones((learner.env.num_envs,), dtype=bool)
        self._before[node] = self._parameters(node)
        steps_before = learner.num_timesteps
        with _seeded_globals(rng, self.device):
            learner.collect_rollouts(learner.env, callback, learner.rollout_buffer, learner.n_steps)
        if callback.episodes:
            self.state["total_reward"][node] = float(np.mean([ep["r"] for ep in callback.episodes]))
        self._save_counters(node)
        return RoundStats(
            learner.num_timesteps - steps_before, list(callback.episodes), self.state["total_reward"][node]
        )

    def train(self, node: int, partition: int, local_update: bool = True) -> tuple[th.Tensor, float]:
        """
        Node n's ``train()`` on its rollout, then its pseudo-gradient.

        :param node: The node.
        :param partition: e_n used this round (its layers z < e_n are its own).
        :param local_update: False: put the node's own layers z < e_n back as they were before
            the round (Algorithm 1 literally; the local critic keeps its update).
        :return: mu_n = theta_before - theta_after over the federated parameters (flat, in
            :attr:`LayerMap.federated` order), and the learner's loss (see :data:`LOSS_KEYS`; NaN if
            it logs none).
        """
        learner, rng = self.learners[node], self.state["rngs"][node]
        logger = learner.logger
        assert isinstance(logger, NodeLogger)
        logger.clear()
        with _seeded_globals(rng, self.device):
            learner.train()
        self._save_counters(node)
        before, after = self._before[node], self._parameters(node)
        gradient = th.cat([(before[name] - after[name]).flatten() for name in self.layer_map.federated])
        if not local_update:
            params = dict(learner.policy.named_parameters())
            with th.no_grad():
                for names in self.layer_map.groups[:partition]:
                    for name in names:
                        params[name].copy_(before[name])
        loss = float("nan")
        for sign, key in LOSS_KEYS:
            if key in logger.recorded:
                loss = sign * float(logger.recorded[key])
                break
        return gradient, loss

    def full_vector(self, vector: th.Tensor) -> th.Tensor:
        """
        :param vector: A flat vector over the federated parameters (e.g. mu).
        :return: The same over every parameter of the policy (``parameters()`` order), zero on the local ones.
        """
        shapes = {name: param.shape for name, param in self.learners[0].policy.named_parameters()}
        pieces = dict(
            zip(
                self.layer_map.federated,
                th.split(vector, [shapes[n].numel() for n in self.layer_map.federated]),
            )
        )
        return th.cat(
            [pieces[name] if name in pieces else vector.new_zeros(shapes[name].numel()) for name in shapes]
        )

    def _save_counters(self, node: int) -> None:
        learner = self.learners[node]
        counters = list(self.state["counters"])
        counters[node] = (int(learner.num_timesteps), int(learner._n_updates))
        self.state["counters"] = counters


class LearnerEstimator(LocalEstimator):
    """
    The local round with SB3 learners: each node's ``collect_rollouts`` and ``train()``, mu_n its parameter change.

    :param learners: The nodes' learners.
    :param local_update: False: the node's own layers z < e_n are put back after its round
        (Algorithm 1 literally).
    """

    name = "learner"

    def __init__(self, learners: LocalLearners, local_update: bool = True):
        self.learners = learners
        self.local_update = local_update

    def local_round(self, tasks: Sequence[NodeTask], plan: EpochPlan) -> LocalRound:
        """
        Alg. 1 lines 9-11 with a learner at every node (each task's policy already composed).

        :param tasks: One task per node.
        :param plan: The epoch's plan (its progress drives the learners' schedules).
        :return: The round's record (no traces: the learners keep their own rollout buffers).
        """
        gradients, losses, rewards, episodes, counts, n_steps = [], [], [], [], [], 0
        for task in tasks:
            stats = self.learners.collect(task.node, plan.progress_remaining)
            gradient, loss = self.learners.train(task.node, task.partition, self.local_update)
            check_finite(gradient, f"node {task.node}, stage 'pseudo-gradient' (epoch {plan.epoch})")
            gradients.append(gradient)
            losses.append(loss)
            rewards.append(stats.total_reward)
            episodes += stats.episodes
            counts.append(len(stats.episodes))
            n_steps += stats.n_steps
        return LocalRound(
            nodes=[task.node for task in tasks],
            gradients=th.stack(gradients),
            losses=np.asarray(losses),
            total_rewards=np.asarray(rewards),
            n_traces=int(np.mean(counts)),
            traces_sampled=int(sum(counts)),
            steps_sampled=n_steps,
            episodes=episodes,
        )

    def make_task(
        self,
        node: int,
        partition: int,
        policy: Any,
        vec_env: Callable[[], gym.vector.VectorEnv],
        seeds: Callable[[], tuple[int, int]],
    ) -> NodeTask:
        """Node n's task: its learner keeps its own env and generator, so neither is built nor drawn."""
        return NodeTask(node=node, partition=partition, policy=policy)

    def start_learning(self) -> None:
        """Every learner resets its env (seeded) before its next rollout: load() then learn() continues exactly."""
        self.learners.start_learning()

    def reseed(self, seed: int) -> None:
        """Restart every node's generator from ``seed``."""
        self.learners.reseed(seed)

    def set_envs(
        self, fed_env: Any, env: Any, n_nodes: int | None, env_kwargs: dict[str, Any] | None
    ) -> None:
        """Give every learner its node's env from the new federation."""
        attach_node_envs(fed_env, env, n_nodes, env_kwargs)
        self.learners.set_envs(
            getattr(fed_env, "node_env_fns", None), getattr(fed_env, "node_vec_env_fns", None)
        )

    def to_global(self, mu: th.Tensor) -> th.Tensor:
        """:return: ``mu`` over every parameter of the global policy, zero on the local (never aggregated) ones."""
        return self.learners.full_vector(mu)

    def __repr__(self) -> str:
        return f"LearnerEstimator({self.learners.learner_class.__name__}, local_update={self.local_update})"


__all__ = [
    "LEARNER_POLICY_ALIASES",
    "FlattenedFederation",
    "LayerMap",
    "LearnerEstimator",
    "LocalLearners",
    "NodeLogger",
    "actor_critic_layer_map",
    "check_local_learner",
    "flatten_hybrid_federation",
    "make_layer_map",
]
