"""``SAGIN-Hotspot-v0``: one RIS-carrying UAV relay serving one ground hotspot from a LEO satellite."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sagin_envs.actions import hybrid_action_space, validate_action
from sagin_envs.config import HotspotProfile, ProfileSampler, SystemConfig
from sagin_envs.simulator import HotspotSimulator, SlotResult, observation_size

#: Which action components change the next state ("dynamic") and which act on the slot's own
#: reward only ("immediate"): the flight moves the UAV, which the next observation holds; the
#: phases set only slot t's rate, and nothing in s[t + 1] depends on them (see
#: :func:`sagin_envs.wrappers.action_dynamics`).
ACTION_DYNAMICS = {"flight": "dynamic", "ris": "immediate"}


def build_config(
    config: SystemConfig | None = None,
    profile: HotspotProfile | ProfileSampler | None = None,
    fas_ratio: float | None = None,
    activation_prob: float | None = None,
    **overrides: Any,
) -> tuple[SystemConfig, HotspotProfile | ProfileSampler]:
    """Turn env keyword arguments into a validated ``SystemConfig`` and a profile.

    ``fas_ratio`` and ``activation_prob`` are hotspot properties: they override the
    default profile's values, and may not be combined with an explicit ``profile``.
    """
    unknown = sorted(set(overrides) - set(SystemConfig.field_names()))
    if unknown:
        valid = sorted([*SystemConfig.field_names(), "profile", "fas_ratio", "activation_prob", "config"])
        raise TypeError(f"unknown SAGIN env argument(s) {unknown}; valid arguments are {valid}")
    base = config if config is not None else SystemConfig()
    if config is not None and not isinstance(config, SystemConfig):
        raise ValueError(f"config must be a SystemConfig, got {type(config).__name__}")
    system = base.replace(**overrides) if overrides else base
    if profile is None:
        changes = {}
        if fas_ratio is not None:
            changes["fas_ratio"] = fas_ratio
        if activation_prob is not None:
            changes["activation_prob"] = activation_prob
        profile = HotspotProfile(**changes)
    elif fas_ratio is not None or activation_prob is not None:
        raise ValueError("fas_ratio and activation_prob are part of profile: pass one or the other, not both")
    elif not isinstance(profile, HotspotProfile) and not callable(profile):
        raise ValueError(
            f"profile must be a HotspotProfile or a callable rng -> HotspotProfile, got {profile!r}"
        )
    return system, profile


def single_info(result: SlotResult | None, simulator: HotspotSimulator, index: int = 0) -> dict[str, Any]:
    """The info dict of one copy: the slot just played (or, at reset, the first slot's state)."""
    state = simulator.state_info()
    info: dict[str, Any] = {
        "user_positions": state["user_positions"][index],
        "fas": state["fas"][index],
        "t": int(state["t"][index]),
    }
    if result is None:
        info.update(
            active=state["active"][index],
            uav_position=state["uav_position"][index],
            satellite_position=state["satellite_position"][index],
        )
        return info
    info.update(
        user_rates_bps=result.user_rates_bps[index],
        active=result.active[index],
        ports=result.ports[index],
        mean_rate_bps=float(result.mean_rate_bps[index]),
        uav_position=result.uav_position[index],
        satellite_position=result.satellite_position[index],
        channel_gains=result.gains[index],
    )
    return info


def render_copy(simulator: HotspotSimulator, last: SlotResult | None, path: list[np.ndarray]) -> np.ndarray:
    """An rgb_array frame of copy 0 of a simulator: the last slot played and the UAV path so far."""
    from sagin_envs.render import render_frame

    return render_frame(
        simulator.config,
        users=simulator.users[0],
        fas=simulator.fas[0],
        active=(last.active[0] if last is not None else simulator.active[0]),
        uav_path=np.array(path),
        satellite=(last.satellite_position[0] if last is not None else simulator.satellite[0]),
        user_rates_bps=None if last is None else last.user_rates_bps[0],
        mean_rate_bps=None if last is None else float(last.mean_rate_bps[0]),
        t=simulator.t,
    )


class SAGINHotspotEnv(gym.Env):
    """
    ## Description
    A LEO satellite broadcasts to the K ground users of one hotspot through a UAV that
    carries a reconfigurable intelligent surface (RIS) of M elements (the reflected
    downlink of the paper, Sec. II). A fraction of the users carry fluid-antenna systems
    (FAS) with H1 x H2 ports and receive on their best port. Each slot the agent steers
    the UAV (yaw and distance; a cartesian step or a target point with ``flight=``) and sets the
    M RIS phases to C discrete levels, to maximise the mean downlink rate of the active
    users (problem (OP_obj), C1-C5).

    ## Action Space
    ``Dict({"flight": Box(0, 1, (2,), float32), "ris": MultiDiscrete([C] * M)})``:
    ris[m] = c -> phase phi_m = 2 pi c / C (C5). The flight's form is the ``flight`` argument:

    * ``"polar"`` (default, the paper): flight[0] -> yaw theta = 2 pi flight[0] (C4),
      flight[1] -> distance v = v_max flight[1] (C3);
    * ``"cartesian"`` (beyond the paper): displacement v_max (2 flight - 1) along (x, y),
      scaled down to length v_max when longer (C3); (0.5, 0.5) hovers. A policy network
      learns the step towards the users more easily in this form, which has no wrap-around
      of the yaw at east;
    * ``"waypoint"`` (beyond the paper): flight -> target point area (2 flight - 1) per
      axis; the UAV flies straight toward it by at most v_max per slot (C3) and stops
      there, so a constant action flies to a point and hovers over it.

    Malformed actions (wrong keys or shapes, NaN, values outside the space) raise
    ``ValueError``.

    The class attribute ``action_dynamics = {"flight": "dynamic", "ris": "immediate"}``
    declares that only the flight changes the next state: the phases of slot t act on r[t]
    alone (used by factored credit assignment, ``sb3_fed.credit``).

    ## Observation Space
    ``Box(-1, 1, (6 + 5K,), float32)``: s[t] = <p^L[t], p^R[t-1], {p^U_k, nu_k[t], q_k}>
    (Sec. III.C), positions normalised (see ``sagin_envs.simulator``). With
    ``observation="relative"`` (beyond the paper) ``(6 + 7K,)``: the same, then every active
    user's horizontal offset from the UAV (0 for an inactive user).

    ## Rewards
    The mean rate of the slot's active users in kbps (r_n[t] = U^R_n[t] / K_n[t],
    Eq. rate); 0 in a slot with no active user.

    ## Starting State
    Users are drawn from the hotspot profile's cluster and FAS flags from its FAS ratio;
    the UAV starts at ``uav_start`` and ``uav_altitude``; the satellite follows the
    handover rule from t = 0.

    ## Episode End
    Truncated after ``horizon`` slots (T = 30); never terminated.

    ## Info
    ``user_rates_bps`` (K,), ``active`` (K,), ``fas`` (K,), ``user_positions`` (K, 3) m,
    ``uav_position`` (3,) m after the move, ``satellite_position`` (3,) m, ``ports`` (K,)
    (chosen port, -1 for non-FAS users), ``mean_rate_bps``, ``channel_gains`` (K,), ``t``.

    ## Arguments
    Every field of :class:`sagin_envs.config.SystemConfig` (``n_users``, ``n_elements``,
    ``phase_levels``, ``ports``, ``fas_size``, ``horizon``, ``area``, ``uav_altitude``,
    ``v_max``, ``link_budget``, ``los``, ``handover``, ``sampler``, ``flight``, ...), plus
    ``profile`` (a :class:`HotspotProfile` or a callable drawing one per episode),
    ``fas_ratio`` and ``activation_prob`` (shortcuts for the default profile), ``config``
    (a whole ``SystemConfig``) and ``render_mode`` (``"rgb_array"``).

    ## Vectorized environment
    ``gym.make_vec("SAGIN-Hotspot-v0", num_envs=B, vectorization_mode="vector_entry_point")``
    gives :class:`sagin_envs.vector.SAGINVectorEnv`, which runs the same simulator on B
    copies at once.

    ## Version History
    * v0: initial version (paper settings, ``link_budget="paper"`` by default).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}
    action_dynamics = ACTION_DYNAMICS

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}"
            )
        self.config, self.profile = build_config(**kwargs)
        self.render_mode = render_mode
        self.simulator = HotspotSimulator(self.config, 1)
        self.action_space = hybrid_action_space(self.config)
        self.observation_space = spaces.Box(
            -1.0, 1.0, shape=(observation_size(self.config),), dtype=np.float32
        )
        self._last: SlotResult | None = None
        self._path: list[np.ndarray] = []

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.simulator.reset(self.np_random, [self.profile])
        self._last = None
        self._path = [self.simulator.uav[0].copy()]
        return self.simulator.observation()[0], single_info(None, self.simulator)

    def step(self, action: dict[str, Any]) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self.simulator.t >= self.config.horizon or not self._path:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        flight, ris = validate_action(action, self.config, None)
        result = self.simulator.step(self.np_random, flight, ris)
        self._last = result
        self._path.append(result.uav_position[0].copy())
        reward = float(result.mean_rate_bps[0]) / 1e3
        truncated = self.simulator.t >= self.config.horizon
        return self.simulator.observation()[0], reward, False, truncated, single_info(result, self.simulator)

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; make the env with render_mode='rgb_array'"
            )
            return None
        return render_copy(self.simulator, self._last, self._path)

    def oracle_lr_channel(self) -> np.ndarray:
        """Privileged CSI for reference policies: the current slot's LR channel at the UAV's position, (M,)."""
        return self.simulator.lr_channel()[0]
