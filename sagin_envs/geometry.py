"""Spatial model of a hotspot (paper Sec. II.A): users, UAV flight and the LEO orbit.

- Users (Sec. II.A "Users Distribution"): fixed within an episode, drawn at reset from
  the hotspot's Gaussian cluster and clipped to the area.
- UAV (Eq. coord_relay, constraints C1-C4): p[t+1] = p[t] + v e(theta), clipped to the
  area, fixed altitude; the flight action is polar (paper) or, beyond the paper, a per-axis
  displacement (``flight="cartesian"``) or a target point (``flight="waypoint"``)
  (:func:`flight_displacement`, :func:`flight_action`).
- LEO satellite (Eq. LEO_p and its handover form): circular orbit in the x-z plane around
  the Earth's centre at [0, 0, -R^E]. The handover rule is a pluggable component chosen by
  name, so new rules can be added without touching the env.

All functions are batched over a leading axis of B hotspot copies.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from sagin_envs.config import HotspotProfile, SystemConfig


def sample_users(
    rng: np.random.Generator, profiles: list[HotspotProfile], config: SystemConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Draw user positions and FAS flags for B hotspots at reset.

    :param rng: random generator
    :param profiles: one profile per hotspot copy (length B)
    :param config: system configuration (K users, area)
    :return: positions (B, K, 3) in metres (z = 0) and FAS flags (B, K) bool
    """
    n_users = config.n_users
    center = np.array([p.center for p in profiles], dtype=np.float64)[:, None, :]
    spread = np.array([p.spread for p in profiles], dtype=np.float64)[:, None, :]
    fas_ratio = np.array([p.fas_ratio for p in profiles], dtype=np.float64)[:, None]
    xy = center + spread * rng.standard_normal((len(profiles), n_users, 2))
    area = np.asarray(config.area)
    xy = np.clip(xy, -area, area)
    positions = np.concatenate([xy, np.zeros((len(profiles), n_users, 1))], axis=-1)
    fas = rng.random((len(profiles), n_users)) < fas_ratio
    return positions, fas


def sample_activation(rng: np.random.Generator, activation_prob: np.ndarray, n_users: int) -> np.ndarray:
    """Per-slot activation nu_{n,k}[t] ~ Bernoulli(activation_prob) (paper Sec. III.C).

    :param activation_prob: (B,) activation probability of each hotspot copy
    :return: (B, K) bool
    """
    return rng.random((activation_prob.shape[0], n_users)) < activation_prob[:, None]


def flight_displacement(
    flight: np.ndarray, config: SystemConfig, position: np.ndarray | None = None
) -> np.ndarray:
    """The horizontal displacement a flight action asks for (Eq. coord_relay, C3-C4).

    ``config.flight == "polar"`` (paper): yaw theta = 2 pi flight[0] (mod 2 pi, C4) and
    distance v = v_max flight[1] (C3), displacement v (cos theta, sin theta).
    ``"cartesian"`` (beyond the paper): displacement v_max (2 flight - 1) per axis, scaled
    down to length v_max when longer (C3), so flight = (0.5, 0.5) hovers.
    ``"waypoint"`` (beyond the paper): flight names the target point area (2 flight - 1) per
    axis, and the UAV moves toward it by at most v_max (C3): the displacement is
    target - p[t], scaled down to length v_max when longer. The UAV stops at its target.

    :param flight: (B, 2) flight actions in [0, 1]
    :param config: system configuration (v_max, flight form, area)
    :param position: (B, 2) or (B, 3) UAV positions before the move; needed by ``"waypoint"`` only
    :return: (B, 2) displacement (dx, dy) in metres, of length at most v_max
    """
    flight = np.asarray(flight, dtype=np.float64)
    if config.flight == "cartesian":
        step = config.v_max * (2.0 * flight - 1.0)
        return _cap(step, config.v_max)
    if config.flight == "waypoint":
        target = np.asarray(config.area) * (2.0 * flight - 1.0)
        return _cap(target - _horizontal(position, "flight_displacement"), config.v_max)
    theta = np.mod(2.0 * np.pi * flight[:, 0], 2.0 * np.pi)
    distance = config.v_max * flight[:, 1]
    return np.stack([distance * np.cos(theta), distance * np.sin(theta)], axis=-1)


def flight_action(
    displacement: np.ndarray, config: SystemConfig, position: np.ndarray | None = None
) -> np.ndarray:
    """The flight action that moves the UAV by ``displacement`` (inverse of :func:`flight_displacement`).

    Lets a policy that plans a move (Eq. coord_relay) speak any flight form. A
    displacement longer than v_max is capped at v_max in its direction (C3). ``"polar"``:
    yaw mod(atan2(dy, dx) / (2 pi), 1) (C4) and distance min(|d|, v_max) / v_max (0 when
    v_max = 0). ``"cartesian"``: (1 + d / v_max) / 2 per axis ((0.5, 0.5) when v_max = 0).
    ``"waypoint"``: the target p[t] + d, as (1 + (p[t] + d) / area) / 2 per axis, clipped to
    the area (C1, C2), where :func:`fly` would clip the move too.

    :param displacement: (B, 2) desired horizontal displacement (dx, dy) in metres
    :param config: system configuration (v_max, flight form, area)
    :param position: (B, 2) or (B, 3) UAV positions before the move; needed by ``"waypoint"`` only
    :return: (B, 2) float64 flight actions in [0, 1] of the config's form
    """
    displacement = np.asarray(displacement, dtype=np.float64)
    v_max = config.v_max
    if config.flight == "waypoint":
        target = _horizontal(position, "flight_action") + _cap(displacement, max(v_max, 0.0))
        return np.clip(0.5 + 0.5 * target / np.asarray(config.area), 0.0, 1.0)
    if config.flight == "cartesian":
        if v_max <= 0:
            return np.full(displacement.shape, 0.5)
        # clip only float rounding: the capped displacement is within v_max per axis
        return np.clip(0.5 + 0.5 * _cap(displacement, v_max) / v_max, 0.0, 1.0)
    distance = np.linalg.norm(displacement, axis=-1)
    yaw = np.mod(np.arctan2(displacement[:, 1], displacement[:, 0]) / (2.0 * np.pi), 1.0)
    step = np.minimum(distance, v_max) / v_max if v_max > 0 else np.zeros_like(distance)
    return np.stack([yaw, step], axis=-1)


def _horizontal(position: np.ndarray | None, caller: str) -> np.ndarray:
    """The (B, 2) horizontal part of UAV positions, which the waypoint form needs."""
    if position is None:
        raise ValueError(f'{caller}: flight="waypoint" needs the UAV position (position=...), got None')
    return np.asarray(position, dtype=np.float64)[..., :2]


def _cap(displacement: np.ndarray, v_max: float) -> np.ndarray:
    """``displacement`` (B, 2) scaled down to length v_max where longer."""
    length = np.linalg.norm(displacement, axis=-1, keepdims=True)
    scale = np.divide(v_max, length, out=np.ones_like(length), where=length > v_max)
    return displacement * scale


def hover_action(config: SystemConfig, position: np.ndarray | None = None) -> np.ndarray:
    """The flight action that keeps the UAV in place: (0, 0) polar, (0.5, 0.5) cartesian, the
    UAV's own position as the target for ``"waypoint"``.

    :param config: system configuration (flight form)
    :param position: (2,) or (3,) UAV position; needed by ``"waypoint"`` only
    :return: (2,) float64 flight action
    """
    where = None if position is None else np.asarray(position, dtype=np.float64)[None]
    return flight_action(np.zeros((1, 2)), config, where)[0]


def fly(position: np.ndarray, flight: np.ndarray, config: SystemConfig) -> np.ndarray:
    """Move the UAV one slot (Eq. coord_relay) under constraints C1-C4.

    The horizontal displacement is :func:`flight_displacement` of the config's flight form:
    ``"polar"`` (paper) maps flight[:, 0] in [0, 1] to the yaw theta = 2 pi flight[0]
    (mod 2 pi, C4) and flight[:, 1] to the distance v = v_max flight[1] (C3);
    ``"cartesian"`` moves by v_max (2 flight - 1) per axis, scaled down to length v_max
    when longer (C3); ``"waypoint"`` moves toward the target area (2 flight - 1) by at most
    v_max. The new position is clipped to the area (C1, C2); the altitude is unchanged.

    :param position: (B, 3) positions before the move
    :param flight: (B, 2) validated flight actions in [0, 1]
    :return: (B, 3) positions after the move
    """
    moved = position.copy()
    moved[:, :2] += flight_displacement(flight, config, position)
    area = np.asarray(config.area)
    moved[:, :2] = np.clip(moved[:, :2], -area, area)
    return moved


class Handover(Protocol):
    """Which satellite serves the hotspot at time t, as its orbit angle."""

    #: seconds one satellite serves before the next enters
    duration: float

    def orbit_angle(self, time_s: np.ndarray) -> np.ndarray: ...


class PaperHandover:
    """The paper's rule: a new satellite enters at phi_enter every Delta t seconds.

    phi_enter = arcsin(-X / R^L), Delta phi = phi_leave - phi_enter, Delta t = Delta phi /
    omega, and phi(t) = phi_enter + omega (t mod Delta t). At paper settings Delta t is
    about 0.13 s, so with 1 s slots a new satellite serves nearly every slot; this is
    implemented as written.
    """

    def __init__(self, config: SystemConfig) -> None:
        radius = config.orbit_radius
        half_width = min(config.area[0], radius)
        self.enter = math.asin(-half_width / radius)
        self.duration = (math.asin(half_width / radius) - self.enter) / config.omega
        self.omega = config.omega

    def orbit_angle(self, time_s: np.ndarray) -> np.ndarray:
        return self.enter + self.omega * np.mod(time_s, self.duration)


class ElevationHandover:
    """A satellite serves while its elevation seen from the hotspot centre exceeds a mask.

    The serving pass starts where the elevation rises above ``min_elevation_deg`` (west)
    and ends where it drops below it (east); the next satellite of the constellation then
    enters at the same angle. At paper settings (550 km, 25 deg) a pass lasts about 274 s.
    """

    def __init__(self, config: SystemConfig) -> None:
        earth, radius = config.earth_radius, config.orbit_radius
        elevation = math.radians(config.min_elevation_deg)
        # Earth-central angle at which a satellite at radius R^L is seen at that elevation.
        central = math.acos(earth * math.cos(elevation) / radius) - elevation
        self.enter = -central
        self.duration = 2.0 * central / config.omega
        self.omega = config.omega

    def orbit_angle(self, time_s: np.ndarray) -> np.ndarray:
        return self.enter + self.omega * np.mod(time_s, self.duration)


HANDOVER_RULES: dict[str, type] = {"paper": PaperHandover, "elevation": ElevationHandover}


def make_handover(config: SystemConfig) -> Handover:
    """The handover rule named by ``config.handover``."""
    return HANDOVER_RULES[config.handover](config)


def satellite_position(orbit_angle: np.ndarray, config: SystemConfig) -> np.ndarray:
    """Eq. (LEO_p): p^L = [R^L sin(phi), 0, -R^E + R^L cos(phi)].

    :param orbit_angle: orbit angles of any shape S
    :return: positions of shape S + (3,) in metres
    """
    radius = config.orbit_radius
    angle = np.asarray(orbit_angle, dtype=np.float64)
    return np.stack(
        [radius * np.sin(angle), np.zeros_like(angle), -config.earth_radius + radius * np.cos(angle)],
        axis=-1,
    )
