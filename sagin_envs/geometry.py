"""Spatial model of a hotspot (paper Sec. II.A): users, UAV flight and the LEO orbit.

- Users (Sec. II.A "Users Distribution"): fixed within an episode, drawn at reset from
  the hotspot's Gaussian cluster and clipped to the area.
- UAV (Eq. coord_relay, constraints C1-C4): p[t+1] = p[t] + v e(theta), clipped to the
  area, fixed altitude.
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


def fly(position: np.ndarray, flight: np.ndarray, config: SystemConfig) -> np.ndarray:
    """Move the UAV one slot (Eq. coord_relay) under constraints C1-C4.

    flight[:, 0] in [0, 1] maps to the yaw theta = 2 pi flight[0] (mod 2 pi, C4) and
    flight[:, 1] to the distance v = v_max flight[1] (C3). The new position is clipped to
    the area (C1, C2); the altitude is unchanged.

    :param position: (B, 3) positions before the move
    :param flight: (B, 2) validated flight actions in [0, 1]
    :return: (B, 3) positions after the move
    """
    theta = np.mod(2.0 * np.pi * flight[:, 0], 2.0 * np.pi)
    distance = config.v_max * flight[:, 1]
    moved = position.copy()
    moved[:, 0] += distance * np.cos(theta)
    moved[:, 1] += distance * np.sin(theta)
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
