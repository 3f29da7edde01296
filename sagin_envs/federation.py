"""A federation of heterogeneous hotspots and the master's virtual environment.

Paper Sec. V.A ("Settings"): the N hotspots differ "by assigning different center
locations and clustering levels for user coordinates, along with random variations in
FAS ratios and activation probabilities" around a common baseline (10 users, FAS ratio
0.5, activation probability 0.8). Paper Sec. IV.C ("Global Training"): the master trains
in a virtual environment built from "statistical features of local states ... with
perturbations, and concrete states are sampled for interaction". docs/design.md (sec. 3.6) fixes the
details left open.

Heterogeneity (:class:`Heterogeneity`, defaults), for a hotspot of half-widths (X, Y):

====================  ==========================================================================
user-cluster centre   c_x ~ U[-0.5, 0.5] X,  c_y ~ U[-0.5, 0.5] Y
cluster spread        s_x ~ U[0.1, 0.4] X,   s_y ~ U[0.1, 0.4] Y (std per axis, drawn apart)
FAS ratio             0.5 + U[-0.3, 0.3], clipped to [0, 1]
activation prob.      0.8 + U[-0.15, 0.15], clipped to [0, 1]
====================  ==========================================================================

Node n's profile depends only on (seed, n), so the first nodes of a larger federation
are the nodes of a smaller one with the same seed.

Virtual environment (:class:`VirtualProfileSampler`, :class:`VirtualPerturbation`):

1. Each node reports :class:`NodeStatistics` computed from its own simulated episodes
   (default 20 resets x T slots, seeded): mean and covariance of user coordinates, FAS
   ratio, activation rate and sample counts. No raw state leaves a node.
2. For every episode of the virtual env the sampler picks one node's statistics, with
   probability proportional to its number of samples (``mixture="nodes"``, default; so
   over episodes the virtual users follow the pooled mixture of the nodes), or uses the
   pooled statistics every time (``mixture="pooled"``), then perturbs them:
   centre + U[-0.05, 0.05] (X, Y), spread (sqrt of the covariance diagonal) x U[0.9, 1.1],
   FAS ratio + U[-0.05, 0.05] and activation rate + U[-0.05, 0.05] (clipped to [0, 1]).
   The result is a concrete :class:`~sagin_envs.config.HotspotProfile`, so every
   episode of the virtual env is a plausible single hotspot.

A ``HotspotProfile`` has a diagonal spread, so the off-diagonal covariance is dropped;
user positions are clipped to the area, so a cluster near the edge reports a slightly
shrunken spread (the virtual env inherits that, as the master would).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from sagin_envs.config import HotspotProfile, SystemConfig
from sagin_envs.geometry import flight_action, hover_action
from sagin_envs.hotspot import build_config
from sagin_envs.vector import SAGINVectorEnv

ENV_ID = "SAGIN-Hotspot-v0"
MIXTURES = ("nodes", "pooled")
#: env arguments a federation sets per node, so they may not be given for all nodes at once
_PER_NODE_ARGUMENTS = ("profile", "fas_ratio", "activation_prob")
#: spawn keys of the seed sequences: node profiles and node statistics use separate streams
_PROFILE_STREAM, _STATISTICS_STREAM = 0, 1
#: smallest spread of a virtual profile, as a fraction of the half-width (HotspotProfile needs > 0)
_MIN_SPREAD_FRACTION = 1e-3


def _check_int(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def _check_range(name: str, value: Any, low: float, high: float) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number in [{low}, {high}], got {value!r}") from None
    if not low <= number <= high:  # also rejects NaN
        raise ValueError(f"{name} must be a number in [{low}, {high}], got {value!r}")
    return number


@dataclass(frozen=True)
class Heterogeneity:
    """How the hotspots of a federation differ (paper Sec. V.A); see the module docstring.

    Every hotspot draws its own values independently and uniformly in the ranges below.
    Positions are fractions of the area's half-widths (X, Y).

    :param center_fraction: cluster centre per axis ~ U[-f, f] x half-width, f in [0, 1]
    :param spread_fraction: cluster std per axis ~ U[low, high] x half-width, 0 < low <= high
    :param fas_ratio: baseline FAS ratio, in [0, 1]
    :param fas_ratio_jitter: FAS ratio = baseline + U[-j, j], clipped to [0, 1]; j in [0, 1]
    :param activation_prob: baseline activation probability, in [0, 1]
    :param activation_prob_jitter: activation = baseline + U[-j, j], clipped to [0, 1]; j in [0, 1]
    """

    center_fraction: float = 0.5
    spread_fraction: tuple[float, float] = (0.1, 0.4)
    fas_ratio: float = 0.5
    fas_ratio_jitter: float = 0.3
    activation_prob: float = 0.8
    activation_prob_jitter: float = 0.15

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "center_fraction", _check_range("center_fraction", self.center_fraction, 0.0, 1.0))
        spread = self.spread_fraction
        if isinstance(spread, str) or not hasattr(spread, "__len__") or len(spread) != 2:
            raise ValueError(f"spread_fraction must be a pair (low, high), got {spread!r}")
        low = _check_range("spread_fraction[0]", spread[0], 0.0, math.inf)
        high = _check_range("spread_fraction[1]", spread[1], 0.0, math.inf)
        if not 0.0 < low <= high or not math.isfinite(high):
            raise ValueError(f"spread_fraction must satisfy 0 < low <= high < inf, got {spread!r}")
        set_(self, "spread_fraction", (low, high))
        for name in ("fas_ratio", "fas_ratio_jitter", "activation_prob", "activation_prob_jitter"):
            set_(self, name, _check_range(name, getattr(self, name), 0.0, 1.0))

    @classmethod
    def homogeneous(cls) -> Heterogeneity:
        """Every hotspot is the default profile (centre 0, spread 0.5 x half-width, 0.5, 0.8)."""
        return cls(
            center_fraction=0.0,
            spread_fraction=(0.5, 0.5),
            fas_ratio_jitter=0.0,
            activation_prob_jitter=0.0,
        )

    def sample(self, rng: np.random.Generator, area: tuple[float, float]) -> HotspotProfile:
        """Draw one hotspot profile for an area of half-widths ``area``."""
        half = np.asarray(area, dtype=np.float64)
        center = rng.uniform(-self.center_fraction, self.center_fraction, size=2) * half
        spread = rng.uniform(*self.spread_fraction, size=2) * half
        fas = self.fas_ratio + rng.uniform(-self.fas_ratio_jitter, self.fas_ratio_jitter)
        active = self.activation_prob + rng.uniform(-self.activation_prob_jitter, self.activation_prob_jitter)
        return HotspotProfile(
            center=(float(center[0]), float(center[1])),
            spread=(float(spread[0]), float(spread[1])),
            fas_ratio=float(np.clip(fas, 0.0, 1.0)),
            activation_prob=float(np.clip(active, 0.0, 1.0)),
        )


@dataclass(frozen=True)
class NodeStatistics:
    """What a local node reports to the master about its hotspot (paper Sec. IV.C).

    Only aggregate statistics, never raw states: positions enter only through their
    mean and covariance. Plain floats and tuples, so it serialises as JSON
    (:meth:`as_dict`) for a real federation.

    :param mean: mean user coordinate (x, y) in metres
    :param covariance: 2 x 2 covariance of user coordinates in m^2
    :param fas_ratio: fraction of users carrying a FAS
    :param activation_rate: fraction of (user, slot) pairs in which the user was active
    :param n_samples: number of user draws behind ``mean``, ``covariance`` and ``fas_ratio``
    :param n_activation_samples: number of (user, slot) pairs behind ``activation_rate``
    """

    mean: tuple[float, float]
    covariance: tuple[tuple[float, float], tuple[float, float]]
    fas_ratio: float
    activation_rate: float
    n_samples: int
    n_activation_samples: int

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        mean = np.asarray(self.mean, dtype=np.float64)
        if mean.shape != (2,) or not np.all(np.isfinite(mean)):
            raise ValueError(f"mean must be 2 finite numbers, got {self.mean!r}")
        cov = np.asarray(self.covariance, dtype=np.float64)
        if cov.shape != (2, 2) or not np.all(np.isfinite(cov)) or not np.allclose(cov, cov.T):
            raise ValueError(f"covariance must be a finite symmetric 2 x 2 matrix, got {self.covariance!r}")
        if np.any(np.diag(cov) < 0):
            raise ValueError(f"covariance must have a non-negative diagonal, got {self.covariance!r}")
        set_(self, "mean", (float(mean[0]), float(mean[1])))
        set_(self, "covariance", tuple(tuple(float(v) for v in row) for row in cov))
        set_(self, "fas_ratio", _check_range("fas_ratio", self.fas_ratio, 0.0, 1.0))
        set_(self, "activation_rate", _check_range("activation_rate", self.activation_rate, 0.0, 1.0))
        set_(self, "n_samples", _check_int("n_samples", self.n_samples, 1))
        set_(self, "n_activation_samples", _check_int("n_activation_samples", self.n_activation_samples, 1))

    @property
    def std(self) -> tuple[float, float]:
        """sqrt of the covariance diagonal: the per-axis spread in metres."""
        return (math.sqrt(self.covariance[0][0]), math.sqrt(self.covariance[1][1]))

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form (lists of floats and ints)."""
        out = asdict(self)
        out["mean"] = list(self.mean)
        out["covariance"] = [list(row) for row in self.covariance]
        return out

    @classmethod
    def from_samples(cls, positions: np.ndarray, fas: np.ndarray, active: np.ndarray) -> NodeStatistics:
        """Summarise a node's own episodes.

        :param positions: (..., K, >= 2) user positions in metres (one row per episode)
        :param fas: (..., K) FAS flags
        :param active: (..., K) activations of every slot played
        """
        xy = np.asarray(positions, dtype=np.float64)[..., :2].reshape(-1, 2)
        fas = np.asarray(fas, dtype=bool).ravel()
        active = np.asarray(active, dtype=bool).ravel()
        if xy.shape[0] < 2 or fas.size != xy.shape[0] or active.size == 0:
            raise ValueError(
                "positions need >= 2 users and one FAS flag each, and active >= 1 entry; "
                f"got {xy.shape[0]} positions, {fas.size} FAS flags, {active.size} activations"
            )
        cov = np.cov(xy, rowvar=False)
        return cls(
            mean=tuple(xy.mean(axis=0)),
            covariance=tuple(map(tuple, cov)),
            fas_ratio=float(fas.mean()),
            activation_rate=float(active.mean()),
            n_samples=xy.shape[0],
            n_activation_samples=active.size,
        )


def pool_statistics(statistics: Sequence[NodeStatistics]) -> NodeStatistics:
    """The statistics of all nodes' samples together (a mixture weighted by sample counts).

    Pooled covariance = sum_n w_n (Sigma_n + mu_n mu_n^T) - mu mu^T with w_n = n_n / sum n,
    using each node's population covariance (the n - 1 correction is undone and redone).
    """
    if len(statistics) == 0:
        raise ValueError("statistics must hold at least one NodeStatistics, got none")
    counts = np.array([s.n_samples for s in statistics], dtype=np.float64)
    weights = counts / counts.sum()
    means = np.array([s.mean for s in statistics])
    # np.cov uses n - 1; second moments need the population (1 / n) form
    covs = np.array([s.covariance for s in statistics]) * ((counts - 1) / counts)[:, None, None]
    mean = weights @ means
    second = np.einsum("n,nij->ij", weights, covs + means[:, :, None] * means[:, None, :])
    total = counts.sum()
    cov = (second - np.outer(mean, mean)) * total / (total - 1)
    n_act = np.array([s.n_activation_samples for s in statistics], dtype=np.float64)
    return NodeStatistics(
        mean=tuple(mean),
        covariance=tuple(map(tuple, cov)),
        fas_ratio=float(weights @ [s.fas_ratio for s in statistics]),
        activation_rate=float(n_act @ [s.activation_rate for s in statistics] / n_act.sum()),
        n_samples=int(total),
        n_activation_samples=int(n_act.sum()),
    )


def collect_node_statistics(
    env: gym.Env | SAGINVectorEnv, episodes: int = 20, seed: int = 0
) -> NodeStatistics:
    """A node's report: statistics of ``episodes`` seeded episodes of its own env.

    The UAV hovers (the hover action of the env's ``flight`` form) with all phases 0 (user
    positions, FAS flags and activations do not depend on the action). With a
    :class:`SAGINVectorEnv` the episodes run as its copies in one batch (``episodes`` is then
    its ``num_envs``); a single env runs them in turn.

    :param env: the node's env (single ``SAGIN-Hotspot-v0`` or a ``SAGINVectorEnv``)
    :param episodes: number of episodes (>= 1)
    :param seed: seed of the first reset
    """
    episodes = _check_int("episodes", episodes, 1)
    seed = _check_int("seed", seed, 0)
    base = env.unwrapped
    if isinstance(base, SAGINVectorEnv):
        if base.num_envs != episodes:
            raise ValueError(f"episodes must equal the vector env's num_envs={base.num_envs}, got {episodes}")
        return _vector_statistics(base, seed)
    config = base.config
    positions, fas, active = [], [], []
    for episode in range(episodes):
        _, info = env.reset(seed=seed + episode)
        # the UAV's flight does not move the users: any action serves, hovering is the plainest
        flight = hover_action(config, info["uav_position"]).astype(np.float32)
        hover = {"flight": flight, "ris": np.zeros(config.n_elements, np.int64)}
        positions.append(info["user_positions"])
        fas.append(info["fas"])
        for _ in range(config.horizon):
            *_, info = env.step(hover)
            active.append(info["active"])
    return NodeStatistics.from_samples(np.array(positions), np.array(fas), np.array(active))


def _vector_statistics(env: SAGINVectorEnv, seed: int) -> NodeStatistics:
    config = env.config
    _, info = env.reset(seed=seed)
    hover = {
        "flight": flight_action(np.zeros((env.num_envs, 2)), config, info["uav_position"]).astype(np.float32),
        "ris": np.zeros((env.num_envs, config.n_elements), np.int64),
    }
    positions, fas = info["user_positions"], info["fas"]
    active = []
    for _ in range(config.horizon):
        *_, info = env.step(hover)
        active.append(info["active"])
    return NodeStatistics.from_samples(positions, fas, np.array(active))


@dataclass(frozen=True)
class VirtualPerturbation:
    """How much the virtual env perturbs the reported statistics for each episode (Sec. IV.C).

    :param center_jitter: centre + U[-j, j] x half-width per axis, j >= 0
    :param spread_jitter: spread x U[1 - j, 1 + j] per axis, j in [0, 1)
    :param fas_ratio_jitter: FAS ratio + U[-j, j], clipped to [0, 1]; j in [0, 1]
    :param activation_prob_jitter: activation + U[-j, j], clipped to [0, 1]; j in [0, 1]
    """

    center_jitter: float = 0.05
    spread_jitter: float = 0.1
    fas_ratio_jitter: float = 0.05
    activation_prob_jitter: float = 0.05

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "center_jitter", _check_range("center_jitter", self.center_jitter, 0.0, 1.0))
        spread = _check_range("spread_jitter", self.spread_jitter, 0.0, 1.0)
        if spread >= 1.0:
            raise ValueError(f"spread_jitter must be a number in [0, 1), got {self.spread_jitter!r}")
        set_(self, "spread_jitter", spread)
        for name in ("fas_ratio_jitter", "activation_prob_jitter"):
            set_(self, name, _check_range(name, getattr(self, name), 0.0, 1.0))


@dataclass(frozen=True)
class VirtualProfileSampler:
    """Draws a new concrete hotspot profile for every episode of the master's virtual env.

    A callable ``rng -> HotspotProfile`` (a :data:`~sagin_envs.config.ProfileSampler`),
    built only from the nodes' reported :class:`NodeStatistics` (paper Sec. IV.C). Pass
    it as the env's ``profile``: the env calls it at every reset with its own generator,
    so ``reset(seed=...)`` makes the virtual episodes repeatable.

    :param statistics: one report per node
    :param area: half-widths (X, Y) of the hotspot area in metres (centres are clipped to it)
    :param perturbation: per-episode perturbation amounts
    :param mixture: ``"nodes"`` (pick one node's statistics per episode, weighted by its
        sample count) or ``"pooled"`` (the pooled statistics every episode)
    """

    statistics: tuple[NodeStatistics, ...]
    area: tuple[float, float]
    perturbation: VirtualPerturbation = field(default_factory=VirtualPerturbation)
    mixture: str = "nodes"

    def __post_init__(self) -> None:
        stats = tuple(self.statistics)
        if not stats or not all(isinstance(s, NodeStatistics) for s in stats):
            raise ValueError("statistics must be a non-empty sequence of NodeStatistics")
        object.__setattr__(self, "statistics", stats)
        area = tuple(float(a) for a in self.area)
        if len(area) != 2 or not all(math.isfinite(a) and a > 0 for a in area):
            raise ValueError(f"area must be two positive half-widths (X, Y), got {self.area!r}")
        object.__setattr__(self, "area", area)
        if not isinstance(self.perturbation, VirtualPerturbation):
            raise ValueError(f"perturbation must be a VirtualPerturbation, got {self.perturbation!r}")
        if self.mixture not in MIXTURES:
            raise ValueError(f"mixture must be one of {list(MIXTURES)}, got {self.mixture!r}")

    @property
    def pooled(self) -> NodeStatistics:
        """The pooled statistics of all nodes."""
        return pool_statistics(self.statistics)

    def __call__(self, rng: np.random.Generator) -> HotspotProfile:
        if self.mixture == "pooled":
            source = self.pooled
        else:
            counts = np.array([s.n_samples for s in self.statistics], dtype=np.float64)
            source = self.statistics[int(rng.choice(len(self.statistics), p=counts / counts.sum()))]
        jitter = self.perturbation
        half = np.asarray(self.area)
        center = np.asarray(source.mean) + rng.uniform(-1.0, 1.0, size=2) * jitter.center_jitter * half
        center = np.clip(center, -half, half)
        spread = np.asarray(source.std) * rng.uniform(
            1.0 - jitter.spread_jitter, 1.0 + jitter.spread_jitter, 2
        )
        spread = np.maximum(spread, _MIN_SPREAD_FRACTION * half)
        fas = source.fas_ratio + rng.uniform(-jitter.fas_ratio_jitter, jitter.fas_ratio_jitter)
        active = source.activation_rate + rng.uniform(
            -jitter.activation_prob_jitter, jitter.activation_prob_jitter
        )
        return HotspotProfile(
            center=(float(center[0]), float(center[1])),
            spread=(float(spread[0]), float(spread[1])),
            fas_ratio=float(np.clip(fas, 0.0, 1.0)),
            activation_prob=float(np.clip(active, 0.0, 1.0)),
        )


def _validate_env_kwargs(env_kwargs: dict[str, Any]) -> SystemConfig:
    per_node = sorted(set(env_kwargs) & set(_PER_NODE_ARGUMENTS))
    if per_node:
        raise ValueError(
            f"{per_node} are set per node by the federation (see Heterogeneity); "
            f"do not pass them as env arguments"
        )
    config_kwargs = {k: v for k, v in env_kwargs.items() if k != "render_mode"}
    config, _ = build_config(**config_kwargs)
    return config


@dataclass
class Federation:
    """N heterogeneous hotspots, one per local node, and the master's virtual env.

    Made by :func:`make_federation`. Node ``n`` is the hotspot ``profiles[n]`` with the
    shared ``env_kwargs`` (paper Sec. V.A); the virtual env (paper Sec. IV.C) is built
    from :meth:`node_statistics` only.

    :param profiles: one hotspot profile per node
    :param env_kwargs: env arguments shared by all nodes (``SystemConfig`` fields, ``render_mode``)
    :param seed: seeds the nodes' statistics episodes
    :param statistics_episodes: episodes each node simulates for its report
    :param perturbation: the virtual env's per-episode perturbation
    :param virtual_mixture: ``"nodes"`` or ``"pooled"``, see :class:`VirtualProfileSampler`
    :param env_id: the registered env every node runs
    """

    profiles: tuple[HotspotProfile, ...]
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    statistics_episodes: int = 20
    perturbation: VirtualPerturbation = field(default_factory=VirtualPerturbation)
    virtual_mixture: str = "nodes"
    env_id: str = ENV_ID
    _statistics: list[NodeStatistics] | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.profiles = tuple(self.profiles)
        if not self.profiles or not all(isinstance(p, HotspotProfile) for p in self.profiles):
            raise ValueError("profiles must be a non-empty sequence of HotspotProfile")
        self.env_kwargs = dict(self.env_kwargs)
        self._config = _validate_env_kwargs(self.env_kwargs)
        self.seed = _check_int("seed", self.seed, 0)
        self.statistics_episodes = _check_int("statistics_episodes", self.statistics_episodes, 1)
        if not isinstance(self.perturbation, VirtualPerturbation):
            raise ValueError(f"perturbation must be a VirtualPerturbation, got {self.perturbation!r}")
        if self.virtual_mixture not in MIXTURES:
            raise ValueError(f"virtual_mixture must be one of {list(MIXTURES)}, got {self.virtual_mixture!r}")

    @property
    def n_nodes(self) -> int:
        """N, the number of hotspots (local nodes)."""
        return len(self.profiles)

    @property
    def config(self) -> SystemConfig:
        """The ``SystemConfig`` shared by every node."""
        return self._config

    def _node(self, n: Any) -> int:
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or not 0 <= n < self.n_nodes:
            raise ValueError(f"n must be a node index in [0, {self.n_nodes - 1}], got {n!r}")
        return int(n)

    def make_env(self, n: int, **overrides: Any) -> gym.Env:
        """Node ``n``'s hotspot as a ``gym.make`` env (standard wrappers and spec).

        :param overrides: env arguments replacing the shared ones (e.g. ``render_mode``)
        """
        kwargs = {**self.env_kwargs, "profile": self.profiles[self._node(n)], **overrides}
        return gym.make(self.env_id, **kwargs)

    def make_vec_env(self, n: int, num_envs: int, **overrides: Any) -> SAGINVectorEnv:
        """``num_envs`` batched copies of node ``n``'s hotspot."""
        profile = self.profiles[self._node(n)]
        num_envs = _check_int("num_envs", num_envs, 1)
        return SAGINVectorEnv(num_envs, profiles=[profile] * num_envs, **{**self.env_kwargs, **overrides})

    def node_report(self, n: int) -> NodeStatistics:
        """
        Node ``n``'s report, computed from its own env alone, as a remote node (a Flower client) does.

        :param n: the node's index
        :return: the same report as ``node_statistics()[n]``
        """
        n = self._node(n)
        if self._statistics is not None:
            return self._statistics[n]
        return collect_node_statistics(
            self.make_vec_env(n, self.statistics_episodes),
            self.statistics_episodes,
            seed=_stream_seed(self.seed, _STATISTICS_STREAM, n),
        )

    def node_statistics(self) -> list[NodeStatistics]:
        """Each node's report (computed once, seeded by ``seed`` and the node index)."""
        if self._statistics is None:
            self._statistics = [self.node_report(n) for n in range(self.n_nodes)]
        return list(self._statistics)

    def virtual_profile_sampler(self) -> VirtualProfileSampler:
        """The master's per-episode profile sampler, built from :meth:`node_statistics` only."""
        return VirtualProfileSampler(
            tuple(self.node_statistics()), self.config.area, self.perturbation, self.virtual_mixture
        )

    def make_virtual_env(self, **overrides: Any) -> gym.Env:
        """The master's virtual env: a new profile from the sampler at every reset."""
        kwargs = {**self.env_kwargs, "profile": self.virtual_profile_sampler(), **overrides}
        return gym.make(self.env_id, **kwargs)

    def make_virtual_vec_env(self, num_envs: int, **overrides: Any) -> SAGINVectorEnv:
        """``num_envs`` batched virtual hotspots; each copy draws its own profile every reset."""
        num_envs = _check_int("num_envs", num_envs, 1)
        sampler = self.virtual_profile_sampler()
        return SAGINVectorEnv(num_envs, profiles=[sampler] * num_envs, **{**self.env_kwargs, **overrides})


def _stream_seed(seed: int, stream: int, node: int) -> int:
    return int(np.random.SeedSequence(seed, spawn_key=(stream, node)).generate_state(1)[0])


def make_federation(
    n_hotspots: int = 5,
    seed: int = 0,
    heterogeneity: Heterogeneity | None = None,
    *,
    statistics_episodes: int = 20,
    perturbation: VirtualPerturbation | None = None,
    virtual_mixture: str = "nodes",
    **env_kwargs: Any,
) -> Federation:
    """N heterogeneous SAGIN hotspots around the paper's baseline (Sec. V.A; docs/design.md, sec. 3.6).

    :param n_hotspots: number of hotspots / local nodes N (paper: 5), >= 1
    :param seed: seeds the profiles and the nodes' statistics (>= 0); node n's profile
        depends only on (seed, n)
    :param heterogeneity: ranges of the per-hotspot draws (default :class:`Heterogeneity`)
    :param statistics_episodes: episodes each node simulates for its :class:`NodeStatistics`
    :param perturbation: the virtual env's per-episode perturbation (default :class:`VirtualPerturbation`)
    :param virtual_mixture: ``"nodes"`` (default) or ``"pooled"``, see :class:`VirtualProfileSampler`
    :param env_kwargs: env arguments shared by every node (``SystemConfig`` fields such as
        ``link_budget``, ``n_users``, ``los``; ``render_mode``)
    """
    n_hotspots = _check_int("n_hotspots", n_hotspots, 1)
    seed = _check_int("seed", seed, 0)
    if heterogeneity is None:
        heterogeneity = Heterogeneity()
    elif not isinstance(heterogeneity, Heterogeneity):
        raise ValueError(f"heterogeneity must be a Heterogeneity or None, got {heterogeneity!r}")
    config = _validate_env_kwargs(env_kwargs)
    profiles = tuple(
        heterogeneity.sample(
            np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_PROFILE_STREAM, n))), config.area
        )
        for n in range(n_hotspots)
    )
    return Federation(
        profiles=profiles,
        env_kwargs=env_kwargs,
        seed=seed,
        statistics_episodes=statistics_episodes,
        perturbation=VirtualPerturbation() if perturbation is None else perturbation,
        virtual_mixture=virtual_mixture,
    )
