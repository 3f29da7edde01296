"""One slot of B hotspots at once: the physics shared by the single and the vector env.

Timing (paper Sec. II and III.C): at the start of slot t the satellite position p^L[t],
the activations nu[t] and the LR fading are drawn and the state
s[t] = <p^L[t], p^R[t-1], {p^U_k, nu_k[t], q_k}> is observed. The action of slot t then
moves the UAV to p^R[t] (Eq. coord_relay) and sets the RIS phases; the slot's rates use
p^R[t], those phases and freshly drawn RU fading (block fading: every NLoS term is new in
every slot).

Observation layout (float32, every entry in [-1, 1]), dimension 6 + 5K:
``[x^L / x_max, y^L, z^L / h_sat, x^R / X, y^R / Y, z^R / z_uav, (x_k / X, y_k / Y, z_k, nu_k, q_k) for k]``
where x_max is the largest |x^L| of a serving pass (the hotspot half-width under the
paper's handover) and h_sat the satellite altitude. Raw values in metres are in ``info``.
With ``observation="relative"`` (beyond the paper) 2K entries follow:
``(nu_k (x_k - x^R) / X, nu_k (y_k - y^R) / Y) for k``, 0 for an inactive user; with
``offset_scale=L`` the offset d_k = (x_k - x^R, y_k - y^R) enters as nu_k d_k / max(L, |d_k|).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sagin_envs.actions import phases
from sagin_envs.channel import ChannelModel, complex_normal
from sagin_envs.config import HotspotProfile, ProfileSampler, SystemConfig
from sagin_envs.geometry import fly, make_handover, sample_activation, sample_users, satellite_position

PER_USER_FEATURES = 5
RELATIVE_FEATURES = 2


def observation_size(config: SystemConfig) -> int:
    """Length of s[t]: satellite (3), UAV (3), 5 features per user, and with
    ``observation="relative"`` the 2 offsets of each user from the UAV."""
    offsets = RELATIVE_FEATURES * config.n_users if config.observation == "relative" else 0
    return 6 + PER_USER_FEATURES * config.n_users + offsets


@dataclass
class SlotResult:
    """What one slot produced for each of the B hotspots."""

    user_rates_bps: np.ndarray  # (B, K), 0 for inactive users
    active: np.ndarray  # (B, K) bool, nu[t] of the slot
    ports: np.ndarray  # (B, K) int64, -1 for non-FAS users
    gains: np.ndarray  # (B, K) |h_{n,k}[t]|^2 on the selected port
    mean_rate_bps: np.ndarray  # (B,), 0 when no user is active
    uav_position: np.ndarray  # (B, 3) after the move
    satellite_position: np.ndarray  # (B, 3) of the slot


class HotspotSimulator:
    """Batched state and dynamics of B independent hotspots.

    :param config: system configuration shared by all copies
    :param num_copies: B
    """

    def __init__(self, config: SystemConfig, num_copies: int) -> None:
        self.config = config
        self.num_copies = num_copies
        self.channel = ChannelModel(config)
        self.handover = make_handover(config)
        passes = satellite_position(self.handover.orbit_angle(np.array([0.0])), config)
        self._satellite_x_scale = max(abs(float(passes[0, 0])), config.area[0])
        self.t = 0
        self.clock_offset = 0.0
        self.profiles: list[HotspotProfile] = []
        # e^{j phi} for every phase index (C5), looked up instead of recomputed per element
        self._phase_factors = np.exp(1j * phases(np.arange(config.phase_levels), config.phase_levels))

    def reset(self, rng: np.random.Generator, profiles: Sequence[HotspotProfile | ProfileSampler]) -> None:
        """Start an episode: draw users, FAS flags and the first slot.

        :param profiles: B profiles, or samplers drawing a concrete profile per episode
        """
        if len(profiles) != self.num_copies:
            raise ValueError(
                f"profiles must have one entry per copy ({self.num_copies}), got {len(profiles)}"
            )
        self.profiles = [p if isinstance(p, HotspotProfile) else p(rng) for p in profiles]
        self.users, self.fas = sample_users(rng, self.profiles, self.config)
        self.activation_prob = np.array([p.activation_prob for p in self.profiles])
        start = [*self.config.uav_start, self.config.uav_altitude]
        self.uav = np.tile(np.asarray(start, dtype=np.float64), (self.num_copies, 1))
        self.t = 0
        self.clock_offset = (
            rng.uniform(0.0, self.handover.duration) if self.config.satellite_start == "random" else 0.0
        )
        self._begin_slot(rng)

    def _begin_slot(self, rng: np.random.Generator) -> None:
        """Draw what is known at the start of slot t: p^L[t], nu[t] and the LR fading."""
        angle = self.handover.orbit_angle(np.array([self.clock_offset + self.t * self.config.slot_duration]))
        self.satellite = np.broadcast_to(satellite_position(angle, self.config), (self.num_copies, 3))
        self.active = sample_activation(rng, self.activation_prob, self.config.n_users)
        self.lr_fading = complex_normal(rng, (self.num_copies, self.config.n_elements))

    def lr_channel(self, uav: np.ndarray | None = None) -> np.ndarray:
        """h^LR of the current slot for UAV positions ``uav`` (default: the current ones), (B, M)."""
        return self.channel.lr_channel(self.satellite, self.uav if uav is None else uav, self.lr_fading)

    def step(self, rng: np.random.Generator, flight: np.ndarray, ris: np.ndarray) -> SlotResult:
        """Play slot t with validated actions and advance to slot t + 1.

        :param flight: (B, 2) in [0, 1]
        :param ris: (B, M) phase indices
        """
        self.uav = fly(self.uav, flight, self.config)
        weights = self.lr_channel() * self._phase_factors[ris]
        port_gains = self.channel.port_gains(rng, weights, self.uav, self.users)
        gains, ports = self.channel.best_port(port_gains, self.fas)
        rates = np.where(self.active, self.channel.rate(gains), 0.0)
        n_active = self.active.sum(axis=-1)
        mean_rate = np.divide(rates.sum(axis=-1), n_active, out=np.zeros(self.num_copies), where=n_active > 0)
        result = SlotResult(
            user_rates_bps=rates,
            active=self.active,
            ports=ports,
            gains=gains,
            mean_rate_bps=mean_rate,
            uav_position=self.uav.copy(),
            satellite_position=np.array(self.satellite),
        )
        self.t += 1
        self._begin_slot(rng)
        return result

    def observation(self) -> np.ndarray:
        """s[t] for every copy, normalised as in the module docstring: (B, 6 + 5K) float32, or
        (B, 6 + 7K) with ``observation="relative"``."""
        config = self.config
        satellite = self.satellite / np.array(
            [self._satellite_x_scale, 1.0, config.satellite_altitude], dtype=np.float64
        )
        area = np.array([config.area[0], config.area[1], config.uav_altitude])
        uav = self.uav / area
        users = np.concatenate(
            [
                self.users[..., :2] / np.asarray(config.area),
                self.users[..., 2:],
                self.active[..., None],
                self.fas[..., None],
            ],
            axis=-1,
        ).reshape(self.num_copies, -1)
        parts = [satellite, uav, users]
        if config.observation == "relative":
            offsets = self.users[..., :2] - self.uav[:, None, :2]
            if config.offset_scale is None:
                offsets = offsets / np.asarray(config.area)
            else:
                # Read on a short scale, the last few steps to a user still move its feature by
                # a useful amount; capping the length keeps a far user's direction, not its distance.
                length = np.linalg.norm(offsets, axis=-1, keepdims=True)
                offsets = offsets / np.maximum(length, config.offset_scale)
            parts.append((offsets * self.active[..., None]).reshape(self.num_copies, -1))
        obs = np.concatenate(parts, axis=-1)
        return np.clip(obs, -1.0, 1.0).astype(np.float32)

    def state_info(self) -> dict[str, np.ndarray]:
        """Raw state of the current slot in metres, batched (B, ...)."""
        return {
            "user_positions": self.users.copy(),
            "fas": self.fas.copy(),
            "active": self.active.copy(),
            "uav_position": self.uav.copy(),
            "satellite_position": np.array(self.satellite),
            "t": np.full(self.num_copies, self.t),
        }
