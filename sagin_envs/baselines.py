"""Non-learning reference policies for ``SAGIN-Hotspot-v0`` (docs/design.md, sec. 3.7).

RL results are reported between these bounds:

- :class:`RandomPolicy`: uniform samples of the action space.
- :class:`AlignedHoverPolicy`: all RIS phases equal; the UAV flies (at most v_max per slot)
  to the centroid of the currently active users and hovers there.
- :class:`CSIOraclePolicy`: knows the slot's LR channel and the RU statistics; co-phases
  the RIS for the sum rate (quantised to C levels, constraint C5) and flies greedily.

A policy is built from the env, ``policy = Policy(env)``, and called as
``action = policy(obs, info)``; the action is accepted by ``env.step``. Every policy works
with the single env and with :class:`~sagin_envs.vector.SAGINVectorEnv` (batched actions).

The policies read the state s[t] of the current slot from the observation (layout in
:mod:`sagin_envs.simulator`): the ``info`` returned by ``step`` describes the slot just
played, and in particular its ``active`` flags are the previous slot's, while the
activations nu[t] of the slot about to be played are only in the observation.

:func:`rollout` plays one episode and :func:`evaluate_reference_policies` gives the mean
rate of each reference policy on each node of a federation.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from sagin_envs.channel import OnesLoS, free_space_gain
from sagin_envs.config import SystemConfig
from sagin_envs.geometry import flight_action, flight_displacement, fly
from sagin_envs.simulator import PER_USER_FEATURES
from sagin_envs.vector import SAGINVectorEnv

#: ``policy(obs, info) -> action``
Policy = Callable[[np.ndarray, dict[str, Any]], dict[str, np.ndarray]]


class _ReferencePolicy:
    """Shared plumbing: the env's config, batching, and decoding s[t] from the observation."""

    def __init__(self, env: gym.Env | SAGINVectorEnv) -> None:
        self.env = env
        self.base = env.unwrapped
        config = getattr(self.base, "config", None)
        if not isinstance(config, SystemConfig):
            raise ValueError(
                f"env must be a SAGIN-Hotspot-v0 env or SAGINVectorEnv, got {type(self.base).__name__}"
            )
        self.config: SystemConfig = config
        self.batched = isinstance(self.base, SAGINVectorEnv)
        self.num_envs = self.base.num_envs if self.batched else 1

    def _state(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """UAV position p^R[t-1] (B, 3), user positions (B, K, 3) in metres and nu[t] (B, K)."""
        config = self.config
        obs = np.asarray(obs, dtype=np.float64).reshape(self.num_envs, -1)
        half = np.asarray(config.area)
        uav = np.concatenate([obs[:, 3:5] * half, np.full((self.num_envs, 1), config.uav_altitude)], axis=-1)
        per_user = obs[:, 6 : 6 + PER_USER_FEATURES * config.n_users].reshape(
            self.num_envs, config.n_users, PER_USER_FEATURES
        )
        users = np.concatenate(
            [per_user[..., :2] * half, np.zeros((self.num_envs, config.n_users, 1))], axis=-1
        )
        active = per_user[..., 3] > 0.5
        return uav, users, active

    def _action(self, flight: np.ndarray, ris: np.ndarray) -> dict[str, np.ndarray]:
        flight = flight.astype(np.float32)
        ris = ris.astype(np.int64)
        if not self.batched:
            return {"flight": flight[0], "ris": ris[0]}
        return {"flight": flight, "ris": ris}


def _served(active: np.ndarray) -> np.ndarray:
    """Which users to serve: the active ones, or every user in a slot with none active."""
    return np.where(active.any(axis=-1, keepdims=True), active, True)


class RandomPolicy(_ReferencePolicy):
    """Uniform samples of the action space (the lower bound).

    :param env: a ``SAGIN-Hotspot-v0`` env or a :class:`SAGINVectorEnv` (batched actions)
    :param seed: seeds the policy's own copy of the action space
    """

    def __init__(self, env: gym.Env | SAGINVectorEnv, seed: int | None = None) -> None:
        super().__init__(env)
        self.action_space = copy.deepcopy(env.action_space)
        self.action_space.seed(seed)

    def __call__(self, obs: np.ndarray, info: dict[str, Any] | None = None) -> dict[str, np.ndarray]:
        return self.action_space.sample()


class AlignedHoverPolicy(_ReferencePolicy):
    """All RIS phases equal (index 0); the UAV flies to the active users' centroid and hovers.

    Each slot the UAV moves straight towards the centroid of the slot's active users (all
    users when none is active), by at most v_max (C3), and stays once there. The move is
    encoded in the env's ``flight`` form (:func:`sagin_envs.geometry.flight_action`). With the
    paper's all-ones LoS equal phases add the LoS terms coherently, so this is what a
    designer without channel knowledge would do.

    :param env: a ``SAGIN-Hotspot-v0`` env or a :class:`SAGINVectorEnv` (batched actions)
    """

    def centroid_offset(self, obs: np.ndarray) -> np.ndarray:
        """The horizontal vector from the UAV to the centroid of the slot's served users.

        :param obs: an observation, or a batch of them
        :return: (B, 2) in metres; the served users are the active ones, or all when none is
        """
        return self._offset(*self._state(obs))

    @staticmethod
    def _offset(uav: np.ndarray, users: np.ndarray, active: np.ndarray) -> np.ndarray:
        """:meth:`centroid_offset` of a decoded state (:meth:`_state`)."""
        served = _served(active)
        centroid = (users[..., :2] * served[..., None]).sum(axis=1) / served.sum(axis=1, keepdims=True)
        return centroid - uav[:, :2]

    def __call__(self, obs: np.ndarray, info: dict[str, Any] | None = None) -> dict[str, np.ndarray]:
        uav, users, active = self._state(obs)  # decoded once: the waypoint form needs the UAV too
        flight = flight_action(self._offset(uav, users, active), self.config, uav)  # capped at v_max (C3)
        return self._action(flight, np.zeros((self.num_envs, self.config.n_elements)))


class CSIOraclePolicy(_ReferencePolicy):
    """Knows the slot's LR channel and the RU statistics; co-phases the RIS and flies greedily.

    Each slot, for every candidate move (hovering, and ``headings`` directions x ``speeds``
    fractions of v_max; told to the env in its ``flight`` form), the oracle

    1. co-phases the RIS for the users it serves (the slot's active users; all users if
       none is active): with c_m = h^LR_m e^{j phi_m} and user k's RU LoS s_{k,m}, it
       maximises sum_k a_k^2 |sum_m c_m s_{k,m}|^2 over the phases, starting from
       phi_m = -arg(h^LR_m sum_k a_k s_{k,m}) and refining with ``refinements`` monotone
       fixed-point steps phi <- arg(conj(h^LR) A c). For the paper's all-ones LoS this is
       exactly phi_m = -arg h^LR_m, which maximises every user's LoS term at once; for
       ``los="upa"`` it is the phase gradient towards the users. Phases are then
       quantised to the C levels (C5).
    2. scores the move by the expected spectral efficiency of the slot, the mean over
       served users of log2(1 + gamma E|h_k|^2) with
       E|h_k|^2 = a_k^2 / (K + 1) (K |LoS_k(c)|^2 + ||c||^2), a_k = lambda / (4 pi d_k^RU)
       at the candidate position (the channel model's path loss);
    3. with ``lookahead`` (default for the all-ones LoS), adds the expected value of the rest of the episode
       under a simple continuation: fly straight at v_max to the best hover point (the
       point maximising the expected rate of all users, who are equally likely to be
       active, found on a coarse and then a fine lattice) and hover there. This one-step
       lookahead ("rollout" over that base policy) keeps the greedy from settling over a
       single nearby user (+2 to 4% mean rate on the default federation, and never below
       aligned-hover there); ``lookahead=False`` is the plain one-slot greedy. Future
       slots assume the LoS power of the candidate's co-phasing for the served users,
       which is exact for the all-ones LoS only: with ``los="upa"`` the co-phasing gain
       depends on the geometry and the continuation misleads, so it is off by default.

    It then plays the best move and its phases. The RU fading of the slot is random and
    known to no one, so the oracle uses only its statistics (and ignores the small extra
    gain of FAS port selection). The LR channel is read at the UAV's position before the
    move (``oracle_lr_channel()``); a move of at most v_max changes it by about v_max /
    d^LR (< 1e-4), which is neglected. Vectorized over copies, candidates, users and
    elements (and future slots and grid points).

    :param env: a ``SAGIN-Hotspot-v0`` env or a :class:`SAGINVectorEnv` (batched actions)
    :param headings: number of candidate flight directions (>= 1)
    :param speeds: candidate flight distances as fractions of v_max, in (0, 1]
    :param refinements: fixed-point steps of the co-phasing (>= 0)
    :param lookahead: add the continuation value (step 3); default: only for ``los="ones"``
    :param grid: lattice points per axis for the hover point of the continuation (>= 2); a
        coarse lattice of the area, then one as fine around its best point
    """

    def __init__(
        self,
        env: gym.Env | SAGINVectorEnv,
        headings: int = 16,
        speeds: Sequence[float] = (0.5, 1.0),
        refinements: int = 2,
        lookahead: bool | None = None,
        grid: int = 13,
    ) -> None:
        super().__init__(env)
        headings = _check_int("headings", headings, 1)
        speeds = np.asarray(speeds, dtype=np.float64).ravel()
        if speeds.size == 0 or not np.all((speeds > 0) & (speeds <= 1)):
            raise ValueError(f"speeds must be fractions of v_max in (0, 1], got {speeds.tolist()}")
        self.refinements = _check_int("refinements", refinements, 0)
        grid = _check_int("grid", grid, 2)
        if not hasattr(self.base, "oracle_lr_channel"):
            raise ValueError(f"env must offer oracle_lr_channel(), got {type(self.base).__name__}")
        self.channel = self.base.simulator.channel
        self.lookahead = isinstance(self.channel.los, OnesLoS) if lookahead is None else bool(lookahead)
        yaw, speed = np.meshgrid(np.arange(headings) / headings, speeds, indexing="ij")
        polar = np.concatenate([np.zeros((1, 2)), np.stack([yaw.ravel(), speed.ravel()], axis=-1)])
        #: candidate moves (1 + headings x len(speeds), 2) in metres: hovering, then headings x
        #: speeds; hovering first wins ties. Defined in polar, so every flight form chooses alike
        self.moves = flight_displacement(polar, self.config.replace(flight="polar"))
        #: the moves as flight actions of the env's form, or None for ``"waypoint"``, whose
        #: actions depend on the UAV's position and are encoded each slot
        self.candidates: np.ndarray | None = polar
        if self.config.flight == "cartesian":
            self.candidates = flight_action(self.moves, self.config)
        elif self.config.flight == "waypoint":
            self.candidates = None
        self.half = np.asarray(self.config.area)
        axis = np.linspace(-1.0, 1.0, grid)
        x, y = np.meshgrid(axis * self.half[0], axis * self.half[1])
        self.hover_points = np.stack([x.ravel(), y.ravel()], axis=-1)  # (G^2, 2) coarse lattice
        x, y = np.meshgrid(axis * 2.0 / (grid - 1) * self.half[0], axis * 2.0 / (grid - 1) * self.half[1])
        self.hover_refine = np.stack([x.ravel(), y.ravel()], axis=-1)  # (G^2, 2) offsets of the fine one

    def __call__(self, obs: np.ndarray, info: dict[str, Any] | None = None) -> dict[str, np.ndarray]:
        config, channel = self.config, self.channel
        uav, users, active = self._state(obs)
        served = _served(active)  # (B, K)
        n_copies, n_cand = self.num_envs, self.moves.shape[0]
        lr = np.asarray(self.base.oracle_lr_channel()).reshape(n_copies, 1, config.n_elements)
        # Candidate positions and the users seen from each: (B * Q, 3) and (B * Q, K, 3).
        start = np.repeat(uav, n_cand, axis=0)
        if self.candidates is None:
            candidates = flight_action(np.tile(self.moves, (n_copies, 1)), config, start)
        else:
            candidates = np.tile(self.candidates, (n_copies, 1))
        moved = fly(start, candidates, config)
        seen = np.repeat(users, n_cand, axis=0)
        scale = channel.ru_scale(moved, seen).reshape(n_copies, n_cand, -1)  # a_k / sqrt(K + 1)
        if isinstance(channel.los, OnesLoS):
            # All-ones LoS: phi_m = -arg h^LR_m is optimal for every user and every position.
            ris = self._quantise(-np.angle(lr))  # (B, 1, M)
            c = lr * np.exp(2j * np.pi * ris / config.phase_levels)
            los = np.broadcast_to(c.sum(axis=-1, keepdims=True), scale.shape)
        else:
            steering = channel.los.ru_steering(moved, seen).reshape(n_copies, n_cand, config.n_users, -1)
            weight = scale * served[:, None, :]
            ris = self._quantise(self._cophase(lr, weight, steering))  # (B, Q, M)
            c = lr * np.exp(2j * np.pi * ris / config.phase_levels)
            los = (steering @ c[..., None])[..., 0]  # (B, Q, K)
        power = np.broadcast_to(np.sum(np.abs(c) ** 2, axis=-1), (n_copies, n_cand))  # ||c||^2
        los_power = np.abs(los) ** 2
        rate = self._efficiency(scale**2, los_power, power[..., None])  # (B, Q, K)
        score = _masked_mean(rate, served[:, None, :])
        remaining = config.horizon - self.base.simulator.t - 1
        if self.lookahead and remaining > 0:
            future_los = _masked_mean(los_power, served[:, None, :])  # (B, Q)
            target = self._hover_point(users, future_los[:, 0], power[:, 0])  # (B, 2)
            path = _straight_path(moved[:, :2].reshape(n_copies, n_cand, 2), target, config.v_max, remaining)
            gain = self._path_gain(path, users)  # (B, Q, S, K)
            future = self._efficiency(gain, future_los[..., None, None], power[..., None, None])
            score = score + future.mean(axis=-1).sum(axis=-1)
        best = np.argmax(score, axis=-1)  # (B,)
        ris = ris[np.arange(n_copies), np.minimum(best, ris.shape[1] - 1)]
        return self._action(candidates.reshape(n_copies, n_cand, 2)[np.arange(n_copies), best], ris)

    def _efficiency(self, gain: np.ndarray, los_power: np.ndarray, power: np.ndarray) -> np.ndarray:
        """log2(1 + gamma a^2 / (K + 1) (K |LoS|^2 + ||c||^2)) for ``gain`` = a^2 / (K + 1)."""
        expected = gain * (self.channel.k_ru * los_power + power)
        return np.log2(1.0 + self.config.snr_linear * expected)

    def _path_gain(self, positions: np.ndarray, users: np.ndarray) -> np.ndarray:
        """a_k^2 / (K + 1) from UAV positions (B, ..., 2) at the cruising altitude to every user."""
        config = self.config
        users = users.reshape(users.shape[0], *([1] * (positions.ndim - 2)), *users.shape[1:])
        dx = positions[..., None, 0] - users[..., 0]
        dy = positions[..., None, 1] - users[..., 1]
        distance = np.sqrt(dx * dx + dy * dy + config.uav_altitude**2)
        return free_space_gain(distance, config.wavelength) ** 2 / (self.channel.k_ru + 1.0)

    def _hover_point(self, users: np.ndarray, los_power: np.ndarray, power: np.ndarray) -> np.ndarray:
        """The point maximising the expected rate of all users, on a coarse then a fine lattice: (B, 2)."""
        n_copies = users.shape[0]
        best = np.zeros((n_copies, 2))
        for points in (np.broadcast_to(self.hover_points, (n_copies, *self.hover_points.shape)), None):
            if points is None:  # fine lattice: +-1 coarse cell around the coarse optimum
                points = np.clip(best[:, None, :] + self.hover_refine, -self.half, self.half)
            gain = self._path_gain(points, users)
            value = self._efficiency(gain, los_power[:, None, None], power[:, None, None]).mean(axis=-1)
            best = np.take_along_axis(points, np.argmax(value, axis=-1)[:, None, None], axis=1)[:, 0]
        return best

    def _cophase(self, lr: np.ndarray, weight: np.ndarray, steering: np.ndarray) -> np.ndarray:
        """Phases maximising sum_k w_k^2 |sum_m h^LR_m e^{j phi_m} s_{k,m}|^2: (B, Q, M).

        Start: phi = -arg(h^LR sum_k w_k s_k); then phi <- arg(conj(h^LR) A c) with
        A = sum_k w_k^2 conj(s_k) s_k^T, which never decreases the objective (A is PSD).
        """
        phase = -np.angle(lr * (weight[..., None, :] @ steering)[..., 0, :])
        if self.refinements:
            back = np.conj(steering)
            for _ in range(self.refinements):
                los = (steering @ (lr * np.exp(1j * phase))[..., None])[..., 0]  # (B, Q, K)
                phase = np.angle(np.conj(lr) * ((weight**2 * los)[..., None, :] @ back)[..., 0, :])
        return phase

    def _quantise(self, phase: np.ndarray) -> np.ndarray:
        """Nearest of the C phase levels (C5) as indices in {0, ..., C - 1}."""
        levels = self.config.phase_levels
        return np.mod(np.rint(np.mod(phase, 2.0 * np.pi) * levels / (2.0 * np.pi)), levels).astype(np.int64)


def _masked_mean(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Mean over the last axis of the entries where ``mask`` holds (mask has >= 1 entry)."""
    return np.sum(values * mask, axis=-1) / np.sum(mask, axis=-1)


def _straight_path(start: np.ndarray, target: np.ndarray, v_max: float, slots: int) -> np.ndarray:
    """Positions over ``slots`` slots from ``start`` (B, Q, 2) to ``target`` (B, 2) at v_max, then hovering.

    :return: (B, Q, slots, 2)
    """
    offset = target[:, None, :] - start  # (B, Q, 2)
    distance = np.linalg.norm(offset, axis=-1, keepdims=True)
    travelled = np.minimum(v_max * np.arange(1, slots + 1), distance[..., None, 0])  # (B, Q, S)
    unit = np.divide(offset, distance, out=np.zeros_like(offset), where=distance > 0)
    return start[:, :, None, :] + travelled[..., None] * unit[:, :, None, :]


def _check_int(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


REFERENCE_POLICIES: dict[str, type[_ReferencePolicy]] = {
    "random": RandomPolicy,
    "aligned-hover": AlignedHoverPolicy,
    "csi-oracle": CSIOraclePolicy,
}


def make_policy(name: str, env: gym.Env | SAGINVectorEnv, seed: int | None = None) -> Policy:
    """The reference policy ``name`` for ``env`` (``seed`` seeds the random policy)."""
    if name not in REFERENCE_POLICIES:
        raise ValueError(f"policy must be one of {list(REFERENCE_POLICIES)}, got {name!r}")
    cls = REFERENCE_POLICIES[name]
    return cls(env, seed=seed) if cls is RandomPolicy else cls(env)


def rollout(
    env: gym.Env | SAGINVectorEnv, policy: Policy, seed: int | None = None, render: bool = False
) -> dict[str, Any]:
    """Play one episode (all copies at once for a vector env).

    :param env: the env (single, or a :class:`SAGINVectorEnv`)
    :param policy: ``policy(obs, info) -> action``
    :param seed: seed of the reset
    :param render: collect ``env.render()`` frames (single env with ``render_mode="rgb_array"``)
    :return: ``rate_kbps`` per slot ((T,), or (T, B) for a vector env; the mean rate of the
        slot's active users), ``mean_rate_kbps`` (mean over slots: a float, or (B,)),
        ``total_reward`` (float or (B,)), ``steps`` and, with ``render``, ``frames``
        (initial state, then one per slot)
    """
    obs, info = env.reset(seed=seed)
    frames = [env.render()] if render else []
    rates, rewards = [], []
    horizon = env.unwrapped.config.horizon
    for _ in range(horizon):
        obs, reward, terminated, truncated, info = env.step(policy(obs, info))
        rates.append(np.asarray(info["mean_rate_bps"], dtype=np.float64) / 1e3)
        rewards.append(np.asarray(reward, dtype=np.float64))
        if render:
            frames.append(env.render())
        if np.all(np.asarray(terminated) | np.asarray(truncated)):
            break
    rate = np.array(rates)
    total = np.sum(rewards, axis=0)
    out: dict[str, Any] = {
        "rate_kbps": rate,
        "mean_rate_kbps": rate.mean(axis=0) if rate.ndim > 1 else float(rate.mean()),
        "total_reward": total if np.ndim(total) else float(total),
        "steps": len(rates),
    }
    if render:
        out["frames"] = frames
    return out


def evaluate_reference_policies(
    federation: Any,
    episodes: int = 20,
    seed: int = 0,
    policies: Sequence[str] | None = None,
    per_episode: bool = False,
) -> dict[str, np.ndarray]:
    """Mean downlink rate (kbps) of each reference policy on each node of a federation.

    Node n runs ``episodes`` episodes as the copies of one vector env; every policy sees
    the same users, activations and fading draws on a node (the env's randomness does not
    depend on the actions), so the comparison is paired.

    :param federation: a :class:`~sagin_envs.federation.Federation`
    :param episodes: episodes per node and policy (>= 1)
    :param seed: seeds the episodes (and the random policy)
    :param policies: names from :data:`REFERENCE_POLICIES` (default: all)
    :param per_episode: return every episode's mean rate, (N, episodes), instead of (N,)
    :return: policy name -> (N,) mean rate per node in kbps (or (N, episodes))
    """
    episodes = _check_int("episodes", episodes, 1)
    seed = _check_int("seed", seed, 0)
    names = list(REFERENCE_POLICIES) if policies is None else list(policies)
    for name in names:
        if name not in REFERENCE_POLICIES:
            raise ValueError(f"policies must be names from {list(REFERENCE_POLICIES)}, got {name!r}")
    results = {name: np.zeros((federation.n_nodes, episodes)) for name in names}
    for node in range(federation.n_nodes):
        env = federation.make_vec_env(node, episodes)
        node_seed = int(np.random.SeedSequence(seed, spawn_key=(node,)).generate_state(1)[0])
        for name in names:
            policy = make_policy(name, env, seed=node_seed)
            results[name][node] = rollout(env, policy, seed=node_seed)["mean_rate_kbps"]
    return results if per_episode else {name: values.mean(axis=1) for name, values in results.items()}


__all__ = [
    "REFERENCE_POLICIES",
    "AlignedHoverPolicy",
    "CSIOraclePolicy",
    "Policy",
    "RandomPolicy",
    "evaluate_reference_policies",
    "make_policy",
    "rollout",
]
