"""Configuration of one SAGIN hotspot: the paper's Table I as validated dataclasses.

``SystemConfig`` holds every physical and simulation parameter of Sec. II and V.A of
the paper (defaults are the paper's); ``HotspotProfile`` holds what differs between
hotspots (user cluster, FAS ratio, activation probability, Sec. V.A "heterogeneity").
Every field is checked on construction and a bad value raises ``ValueError`` naming
the parameter and its allowed range.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

SPEED_OF_LIGHT = 299_792_458.0

LINK_BUDGETS = ("physical", "paper")
LOS_MODELS = ("ones", "upa")
HANDOVERS = ("paper", "elevation")
SAMPLERS = ("fast", "reference")
SATELLITE_STARTS = ("pass_start", "random")
FLIGHT_MODELS = ("polar", "cartesian", "waypoint")
OBSERVATIONS = ("paper", "relative")


def _check_positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value <= 0:
        raise ValueError(f"{name} must be a positive integer (>= 1), got {value!r}")
    return int(value)


def _check_positive(name: str, value: Any) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number (> 0), got {value!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive finite number (> 0), got {value!r}")
    return value


def _check_finite(name: str, value: Any) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number, got {value!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return value


def _check_probability(name: str, value: Any) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}") from None
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}")
    return value


def _check_pair(name: str, value: Any, check: Callable[[str, Any], Any]) -> tuple:
    if isinstance(value, str) or not hasattr(value, "__len__") or len(value) != 2:
        raise ValueError(f"{name} must be a tuple of 2 values, got {value!r}")
    return tuple(check(f"{name}[{i}]", v) for i, v in enumerate(value))


def _check_choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise ValueError(f"{name} must be one of {list(choices)}, got {value!r}")
    return value


@dataclass(frozen=True)
class HotspotProfile:
    """What makes one hotspot different from another (paper Sec. V.A).

    Users are drawn at reset from a Gaussian cluster around ``center`` with standard
    deviations ``spread`` along x and y, clipped to the hotspot area.

    :param center: user-cluster centre (x, y) in metres
    :param spread: standard deviation of user coordinates (x, y) in metres, > 0
    :param fas_ratio: probability that a user carries a fluid antenna (FAS), in [0, 1]
    :param activation_prob: probability that a user is active in a slot (nu), in [0, 1]
    """

    center: tuple[float, float] = (0.0, 0.0)
    spread: tuple[float, float] = (250.0, 250.0)
    fas_ratio: float = 0.5
    activation_prob: float = 0.8

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _check_pair("center", self.center, _check_finite))
        object.__setattr__(self, "spread", _check_pair("spread", self.spread, _check_positive))
        object.__setattr__(self, "fas_ratio", _check_probability("fas_ratio", self.fas_ratio))
        object.__setattr__(
            self, "activation_prob", _check_probability("activation_prob", self.activation_prob)
        )


#: A callable drawing a fresh concrete profile per episode (used by the virtual env).
ProfileSampler = Callable[[np.random.Generator], HotspotProfile]


@dataclass(frozen=True)
class SystemConfig:
    """Physical and simulation parameters of one hotspot (paper Table I and Sec. V.A).

    :param n_users: users per hotspot K (paper: 10)
    :param n_elements: RIS elements M (paper: 120)
    :param phase_levels: discrete phase levels C, phi = 2 pi c / C (C5; paper: 50)
    :param ports: FAS port grid (H1, H2) (paper: 5 x 5)
    :param fas_size: FAS size (W1, W2) in wavelengths (paper: 3 x 3)
    :param horizon: slots per episode T (paper: 30)
    :param area: hotspot half-widths (X, Y) in metres, C1-C2 (paper: 500 x 500)
    :param uav_altitude: fixed cruising altitude z^R in metres (paper: 100)
    :param uav_start: take-off position (x, y) in metres (paper: origin)
    :param v_max: largest flight distance per slot in metres, C3 (paper: 12)
    :param slot_duration: seconds per slot (paper: 1 "time unit")
    :param carrier_frequency: f_c in Hz (paper: 11.7 GHz)
    :param bandwidth: B in Hz (paper: 20 MHz)
    :param eirp_density_dbw: EIRP spectral density in dBW per 4 kHz (paper: -16.82)
    :param noise_density_dbm: N0 in dBm/Hz (paper: -174)
    :param k_ru_db: Rician factor of the RU link in dB (paper: 10)
    :param k_lr_db: Rician factor of the LR link in dB (paper: 15)
    :param omega: satellite angular velocity in rad/s (paper: 0.001076)
    :param satellite_altitude: in metres (paper: 550 km)
    :param earth_radius: in metres (6371 km)
    :param min_elevation_deg: lowest serving elevation for ``handover="elevation"``
    :param link_budget: ``"paper"`` (LR distance in km, reproduces the paper's rates) or
        ``"physical"`` (SI units, the equations as written)
    :param los: line-of-sight model, ``"ones"`` (paper) or ``"upa"`` (planar-array steering)
    :param handover: satellite handover rule, ``"paper"`` (t mod Delta t) or ``"elevation"``
    :param sampler: channel sampler, ``"fast"`` (exact O(M + H^2)) or ``"reference"`` (literal O(M H))
    :param satellite_start: where an episode starts in the serving pass: ``"pass_start"`` (the
        satellite clock starts at t = 0, as the paper's formula) or ``"random"`` (a uniform
        offset within the pass, drawn at reset; with ``handover="elevation"`` episodes then
        see every part of a pass, not only its first T slots)
    :param flight: form of the flight action, ``"polar"`` (paper, C3-C4: flight[0] is the yaw
        as a fraction of a turn, flight[1] the distance as a fraction of v_max) or
        ``"cartesian"`` (beyond the paper: displacement v_max (2 flight - 1) per axis, scaled
        down to length v_max when longer, so (0.5, 0.5) hovers) or ``"waypoint"`` (beyond the
        paper: flight names a target point area (2 flight - 1) per axis, and the UAV flies toward
        it by at most v_max per slot, so it stops there)
    :param observation: what s[t] holds, ``"paper"`` (Sec. III.C: positions, activations and FAS
        flags) or ``"relative"`` (beyond the paper: the same, followed by every active user's offset
        from the UAV, nu_k (p^U_k - p^R[t-1]) per horizontal axis; no new information, but the
        way to the active users becomes a linear function of s[t])
    :param offset_scale: with ``observation="relative"``, the length in metres that the users'
        offsets are read on. ``None`` (default): each offset divided by the half-widths (X, Y) per
        axis. A length L (beyond the paper): the offset d divided by max(L, |d|), so within L of the
        UAV it is d / L and a step of v_max moves it by v_max / L, and farther away it is the unit
        vector toward the user
    """

    n_users: int = 10
    n_elements: int = 120
    phase_levels: int = 50
    ports: tuple[int, int] = (5, 5)
    fas_size: tuple[float, float] = (3.0, 3.0)
    horizon: int = 30
    area: tuple[float, float] = (500.0, 500.0)
    uav_altitude: float = 100.0
    uav_start: tuple[float, float] = (0.0, 0.0)
    v_max: float = 12.0
    slot_duration: float = 1.0
    carrier_frequency: float = 11.7e9
    bandwidth: float = 20e6
    eirp_density_dbw: float = -16.82
    noise_density_dbm: float = -174.0
    k_ru_db: float = 10.0
    k_lr_db: float = 15.0
    omega: float = 0.001076
    satellite_altitude: float = 550e3
    earth_radius: float = 6371e3
    min_elevation_deg: float = 25.0
    link_budget: str = "paper"
    los: str = "ones"
    handover: str = "paper"
    sampler: str = "fast"
    satellite_start: str = "pass_start"
    flight: str = "polar"
    observation: str = "paper"
    offset_scale: float | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        for name in ("n_users", "n_elements", "horizon"):
            set_(self, name, _check_positive_int(name, getattr(self, name)))
        if not isinstance(self.phase_levels, int | np.integer) or self.phase_levels < 2:
            raise ValueError(f"phase_levels must be an integer >= 2, got {self.phase_levels!r}")
        set_(self, "phase_levels", int(self.phase_levels))
        set_(self, "ports", _check_pair("ports", self.ports, _check_positive_int))
        set_(self, "fas_size", _check_pair("fas_size", self.fas_size, _check_positive))
        set_(self, "area", _check_pair("area", self.area, _check_positive))
        start = _check_pair("uav_start", self.uav_start, _check_finite)
        if abs(start[0]) > self.area[0] or abs(start[1]) > self.area[1]:
            raise ValueError(f"uav_start must lie inside the area +-{self.area}, got {start}")
        set_(self, "uav_start", start)
        for name in (
            "uav_altitude",
            "slot_duration",
            "carrier_frequency",
            "bandwidth",
            "omega",
            "satellite_altitude",
            "earth_radius",
        ):
            set_(self, name, _check_positive(name, getattr(self, name)))
        v_max = _check_finite("v_max", self.v_max)
        if v_max < 0:
            raise ValueError(f"v_max must be >= 0, got {v_max!r}")
        set_(self, "v_max", v_max)
        for name in ("eirp_density_dbw", "noise_density_dbm", "k_ru_db", "k_lr_db"):
            set_(self, name, _check_finite(name, getattr(self, name)))
        elevation = _check_finite("min_elevation_deg", self.min_elevation_deg)
        if not 0.0 <= elevation < 90.0:
            raise ValueError(f"min_elevation_deg must be in [0, 90), got {elevation!r}")
        set_(self, "min_elevation_deg", elevation)
        _check_choice("link_budget", self.link_budget, LINK_BUDGETS)
        _check_choice("los", self.los, LOS_MODELS)
        _check_choice("handover", self.handover, HANDOVERS)
        _check_choice("sampler", self.sampler, SAMPLERS)
        _check_choice("satellite_start", self.satellite_start, SATELLITE_STARTS)
        _check_choice("flight", self.flight, FLIGHT_MODELS)
        _check_choice("observation", self.observation, OBSERVATIONS)
        if self.offset_scale is not None:
            if self.observation != "relative":
                raise ValueError(
                    f"offset_scale applies to observation='relative' only, got observation={self.observation!r}"
                )
            set_(self, "offset_scale", _check_positive("offset_scale", self.offset_scale))

    # Derived quantities of the link budget (paper Sec. II.D and Table I).
    @property
    def n_ports(self) -> int:
        """H = H1 x H2."""
        return self.ports[0] * self.ports[1]

    @property
    def wavelength(self) -> float:
        """lambda = c / f_c in metres."""
        return SPEED_OF_LIGHT / self.carrier_frequency

    @property
    def transmit_power_w(self) -> float:
        """P = PSD_EIRP x (B / 4 kHz) in watts (about 20.17 dBW at paper settings)."""
        return 10.0 ** (self.eirp_density_dbw / 10.0) * (self.bandwidth / 4e3)

    @property
    def noise_power_w(self) -> float:
        """sigma^2 = N0 x B in watts."""
        return 10.0 ** ((self.noise_density_dbm - 30.0) / 10.0) * self.bandwidth

    @property
    def snr_linear(self) -> float:
        """Average transmit SNR gamma_bar = P / sigma^2 of Eq. (rate)."""
        return self.transmit_power_w / self.noise_power_w

    @property
    def k_ru(self) -> float:
        return 10.0 ** (self.k_ru_db / 10.0)

    @property
    def k_lr(self) -> float:
        return 10.0 ** (self.k_lr_db / 10.0)

    @property
    def orbit_radius(self) -> float:
        """R^L = R^E + satellite altitude."""
        return self.earth_radius + self.satellite_altitude

    def replace(self, **changes: Any) -> SystemConfig:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls) if not f.name.startswith("_"))
