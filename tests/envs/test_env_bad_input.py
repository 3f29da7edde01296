"""Bad input: invalid keyword arguments and malformed actions raise clear errors, never a silent clip."""

from __future__ import annotations

import re
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import sagin_envs  # noqa: F401  (registers SAGIN-Hotspot-v0)
from sagin_envs import HotspotProfile, SAGINHotspotEnv, SAGINVectorEnv, SystemConfig

POSITIVE_INT = r"positive integer \(>= 1\)"
PROBABILITY = re.escape("probability in [0, 1]")

# (keyword arguments, regex the message must match: the parameter's name and its allowed range)
BAD_KWARGS: list[tuple[dict[str, Any], str]] = [
    *[
        ({name: value}, rf"{name} must be a {POSITIVE_INT}")
        for name in ("n_users", "n_elements", "horizon")
        for value in (0, -3, 2.5, True)
    ],
    ({"ports": (0, 5)}, rf"ports\[0\] must be a {POSITIVE_INT}"),
    ({"ports": (5, -1)}, rf"ports\[1\] must be a {POSITIVE_INT}"),
    ({"ports": (5, 2.0)}, rf"ports\[1\] must be a {POSITIVE_INT}"),
    ({"phase_levels": 1}, r"phase_levels must be an integer >= 2"),
    ({"phase_levels": 0}, r"phase_levels must be an integer >= 2"),
    ({"phase_levels": 8.5}, r"phase_levels must be an integer >= 2"),
    *[
        ({name: value}, rf"{name} must be a {PROBABILITY}")
        for name in ("fas_ratio", "activation_prob")
        for value in (-0.1, 1.5, float("nan"), "high")
    ],
    ({"link_budget": "lab"}, re.escape("link_budget must be one of ['physical', 'paper']")),
    ({"los": "rayleigh"}, re.escape("los must be one of ['ones', 'upa']")),
    ({"handover": "never"}, re.escape("handover must be one of ['paper', 'elevation']")),
    ({"sampler": "slow"}, re.escape("sampler must be one of ['fast', 'reference']")),
    (
        {"flight": "spherical"},
        re.escape("flight must be one of ['polar', 'cartesian', 'waypoint'], got 'spherical'"),
    ),
    ({"flight": None}, re.escape("flight must be one of ['polar', 'cartesian', 'waypoint'], got None")),
    ({"observation": "raw"}, re.escape("observation must be one of ['paper', 'relative'], got 'raw'")),
    ({"offset_scale": 100.0}, re.escape("offset_scale applies to observation='relative' only")),
    ({"offset_scale": 0.0, "observation": "relative"}, r"offset_scale must be a positive"),
    ({"offset_scale": "near", "observation": "relative"}, r"offset_scale must be a positive"),
    ({"ports": (5,)}, r"ports must be a tuple of 2 values"),
    ({"ports": (5, 5, 5)}, r"ports must be a tuple of 2 values"),
    ({"ports": 25}, r"ports must be a tuple of 2 values"),
    ({"fas_size": (3.0,)}, r"fas_size must be a tuple of 2 values"),
    ({"fas_size": (3.0, 0.0)}, r"fas_size\[1\] must be a positive"),
    ({"area": (500.0, 500.0, 10.0)}, r"area must be a tuple of 2 values"),
    ({"area": "wide"}, r"area must be a tuple of 2 values"),
    ({"area": (-500.0, 500.0)}, r"area\[0\] must be a positive"),
    ({"v_max": -1.0}, r"v_max must be >= 0"),
    ({"v_max": float("nan")}, r"v_max must be a finite number"),
    ({"uav_start": (600.0, 0.0)}, r"uav_start must lie inside the area"),
    ({"uav_start": (0.0, -500.1)}, r"uav_start must lie inside the area"),
    ({"uav_start": (10.0, 10.0), "area": (5.0, 50.0)}, r"uav_start must lie inside the area"),
    ({"uav_start": (0.0,)}, r"uav_start must be a tuple of 2 values"),
    ({"uav_altitude": 0.0}, r"uav_altitude must be a positive"),
    ({"bandwidth": -20e6}, r"bandwidth must be a positive"),
    ({"carrier_frequency": float("inf")}, r"carrier_frequency must be a positive finite"),
    ({"k_ru_db": float("nan")}, r"k_ru_db must be a finite number"),
    ({"min_elevation_deg": 95.0}, re.escape("min_elevation_deg must be in [0, 90)")),
    ({"render_mode": "ansi"}, r"render_mode must be one of \['rgb_array'\]"),
    ({"profile": HotspotProfile(), "fas_ratio": 0.3}, r"fas_ratio and activation_prob are part of profile"),
    ({"profile": "baseline"}, r"profile must be a HotspotProfile"),
    ({"config": {"n_users": 3}}, r"config must be a SystemConfig"),
]


def _id(case: tuple[dict[str, Any], str]) -> str:
    return ",".join(f"{k}={v!r}" for k, v in case[0].items())[:60]


@pytest.mark.filterwarnings("ignore:.*render_mode.*:UserWarning")
@pytest.mark.parametrize(("kwargs", "message"), BAD_KWARGS, ids=[_id(c) for c in BAD_KWARGS])
def test_invalid_keyword_raises_value_error_naming_it(kwargs: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        SAGINHotspotEnv(**kwargs)
    with pytest.raises(ValueError, match=message):
        gym.make("SAGIN-Hotspot-v0", **kwargs)
    with pytest.raises(ValueError, match=message):
        SAGINVectorEnv(num_envs=2, **kwargs)


def test_unknown_keyword_raises_type_error_listing_valid_ones() -> None:
    for make in (SAGINHotspotEnv, lambda **kw: gym.make("SAGIN-Hotspot-v0", **kw)):
        with pytest.raises(TypeError, match=r"unknown SAGIN env argument\(s\) \['n_user'\].*n_users"):
            make(n_user=5)
    with pytest.raises(TypeError, match="unknown"):
        gym.make_vec("SAGIN-Hotspot-v0", num_envs=2, vectorization_mode="vector_entry_point", colour="red")


def test_config_validates_on_replace_too() -> None:
    config = SystemConfig()
    with pytest.raises(ValueError, match="n_elements"):
        config.replace(n_elements=0)
    with pytest.raises(ValueError, match="spread"):
        HotspotProfile(spread=(0.0, 1.0))
    with pytest.raises(ValueError, match="center"):
        HotspotProfile(center=(float("inf"), 0.0))


def test_boundary_values_are_accepted() -> None:
    env = SAGINHotspotEnv(
        n_users=1,
        n_elements=1,
        phase_levels=2,
        horizon=1,
        ports=(1, 1),
        fas_ratio=1.0,
        activation_prob=0.0,
        v_max=0.0,
        uav_start=(500.0, -500.0),
        min_elevation_deg=0.0,
    )
    env.reset(seed=0)
    _, reward, _, truncated, info = env.step({"flight": np.array([1.0, 1.0]), "ris": np.array([1])})
    assert reward == 0.0 and truncated
    np.testing.assert_array_equal(info["uav_position"], [500.0, -500.0, 100.0])  # v_max = 0: no move


# ------------------------------------------------------------------------------- actions

M, C = 8, 4


def good() -> dict[str, Any]:
    return {"flight": np.array([0.5, 0.5], dtype=np.float32), "ris": np.zeros(M, dtype=np.int64)}


def _with(**changes: Any) -> dict[str, Any]:
    action = good()
    action.update(changes)
    return action


BAD_ACTIONS: list[tuple[str, Any, str]] = [
    ("missing ris", {"flight": np.array([0.5, 0.5])}, r"keys \['flight', 'ris'\]"),
    ("missing flight", {"ris": np.zeros(M, dtype=np.int64)}, r"keys \['flight', 'ris'\]"),
    ("extra key", {**good(), "power": 1.0}, r"keys \['flight', 'ris'\]"),
    ("renamed key", {"flight": np.array([0.5, 0.5]), "phases": np.zeros(M)}, r"keys \['flight', 'ris'\]"),
    ("not a dict", np.zeros(2 + M), r"action must be a dict"),
    ("tuple", (np.array([0.5, 0.5]), np.zeros(M)), r"action must be a dict"),
    (
        "flight 3 values",
        _with(flight=np.array([0.5, 0.5, 0.5])),
        r"action\['flight'\] must have shape \(2,\)",
    ),
    ("flight scalar", _with(flight=0.5), r"action\['flight'\] must have shape \(2,\)"),
    ("flight batched", _with(flight=np.array([[0.5, 0.5]])), r"action\['flight'\] must have shape \(2,\)"),
    (
        "ris too short",
        _with(ris=np.zeros(M - 1, dtype=np.int64)),
        rf"action\['ris'\] must have shape \({M},\)",
    ),
    ("ris 2-d", _with(ris=np.zeros((1, M), dtype=np.int64)), rf"action\['ris'\] must have shape \({M},\)"),
    ("phase == C", _with(ris=np.full(M, C)), rf"phase indices must lie in \[0, {C - 1}\]"),
    (
        "phase 10 C",
        _with(ris=np.array([0] * (M - 1) + [10 * C])),
        rf"phase indices must lie in \[0, {C - 1}\]",
    ),
    (
        "phase negative",
        _with(ris=np.array([-1] + [0] * (M - 1))),
        rf"phase indices must lie in \[0, {C - 1}\]",
    ),
    ("phase non-integer", _with(ris=np.array([1.5] + [0.0] * (M - 1))), r"integer phase indices"),
    ("phase NaN", _with(ris=np.array([np.nan] + [0.0] * (M - 1))), r"integer phase indices"),
    ("phase inf", _with(ris=np.array([np.inf] + [0.0] * (M - 1))), r"integer phase indices"),
    ("phase bool", _with(ris=np.zeros(M, dtype=bool)), r"integer phase indices"),
    ("phase string", _with(ris=np.array(["0"] * M)), r"integer phase indices"),
    (
        "phase huge uint",
        _with(ris=np.array([2**63 + 5] + [0] * (M - 1), dtype=np.uint64)),
        r"got min 0 max 9223",
    ),
    (
        "phase huge float",
        _with(ris=np.array([1e30] + [0.0] * (M - 1))),
        r"lie in \[0, 3\], got min 0.0 max 1e\+30",
    ),
    ("ris ragged", _with(ris=[0, [1], 2, 3, 0, 0, 0, 0]), r"action\['ris'\] must be an array of integer"),
    ("flight strings", _with(flight=["a", "b"]), r"action\['flight'\] must be an array of real numbers"),
    (
        "flight complex",
        _with(flight=np.array([0.5 + 1j, 0.5])),
        r"action\['flight'\] must be an array of real",
    ),
    ("flight py complex", _with(flight=[0.5 + 0.1j, 0.5]), r"action\['flight'\] must be an array of real"),
    ("flight ragged", _with(flight=[0.5, [0.5]]), r"action\['flight'\] must be an array of real numbers"),
    ("flight None", _with(flight=None), r"action\['flight'\] must be an array of real numbers"),
    ("flight NaN", _with(flight=np.array([np.nan, 0.5])), r"action\['flight'\] must be finite"),
    ("flight +inf", _with(flight=np.array([0.5, np.inf])), r"action\['flight'\] must be finite"),
    ("flight -inf", _with(flight=np.array([-np.inf, 0.5])), r"action\['flight'\] must be finite"),
    (
        "flight < 0",
        _with(flight=np.array([-0.01, 0.5])),
        re.escape("action['flight'] values must lie in [0, 1]"),
    ),
    (
        "flight > 1",
        _with(flight=np.array([0.5, 1.01])),
        re.escape("action['flight'] values must lie in [0, 1]"),
    ),
    (
        "flight yaw 2",
        _with(flight=np.array([2.0, 0.5])),
        re.escape("action['flight'] values must lie in [0, 1]"),
    ),
    (
        "flight -1",
        _with(flight=np.array([0.5, -1.0])),
        re.escape("action['flight'] values must lie in [0, 1]"),
    ),
]


@pytest.mark.parametrize(("action", "message"), [c[1:] for c in BAD_ACTIONS], ids=[c[0] for c in BAD_ACTIONS])
def test_malformed_action_raises_value_error(action: Any, message: str) -> None:
    env = SAGINHotspotEnv(n_users=2, n_elements=M, phase_levels=C, horizon=3)
    env.reset(seed=0)
    uav = env.simulator.uav.copy()
    with pytest.raises(ValueError, match=message):
        env.step(action)
    # nothing was played: the slot and the UAV are unchanged, and a valid action still works
    assert env.simulator.t == 0
    np.testing.assert_array_equal(env.simulator.uav, uav)
    _, _, _, _, info = env.step(good())
    assert info["t"] == 1


def _batched(action: dict[str, Any], num_copies: int) -> dict[str, np.ndarray]:
    """Good actions where copy 1 carries the bad value (every copy, if its shape or kind differs)."""
    batch = {key: np.stack([np.asarray(value)] * num_copies) for key, value in good().items()}
    for key, ref in good().items():
        bad = np.asarray(action[key])
        if bad.shape == ref.shape and bad.dtype.kind == ref.dtype.kind:
            batch[key] = batch[key].astype(bad.dtype)
            batch[key][1] = bad
        elif bad.dtype != ref.dtype or not np.array_equal(bad, ref):
            batch[key] = np.stack([bad] * num_copies)
    return batch


def _stackable(action: Any) -> bool:
    if not isinstance(action, dict) or set(action) != {"flight", "ris"}:
        return False
    try:
        return all(np.asarray(value).dtype != object for value in action.values())
    except ValueError:  # ragged
        return False


BATCHABLE = [c for c in BAD_ACTIONS if _stackable(c[1])]


@pytest.mark.parametrize(("action", "message"), [c[1:] for c in BATCHABLE], ids=[c[0] for c in BATCHABLE])
def test_malformed_batched_action_raises_value_error(action: dict[str, Any], message: str) -> None:
    """The same errors from the vector env (the expected shapes get the batch axis)."""
    b = 3
    env = SAGINVectorEnv(num_envs=b, n_users=2, n_elements=M, phase_levels=C, horizon=3)
    env.reset(seed=0)
    message = message.replace(r"\(2,\)", rf"\({b}, 2\)").replace(rf"\({M},\)", rf"\({b}, {M}\)")
    with pytest.raises(ValueError, match=message):
        env.step(_batched(action, b))
    assert env.simulator.t == 0
    env.step(_batched(good(), b))
    assert env.simulator.t == 1


def test_flight_edges_and_float_rounding_are_accepted() -> None:
    env = SAGINHotspotEnv(n_users=2, n_elements=M, phase_levels=C, horizon=4)
    env.reset(seed=0)
    for flight in ([0.0, 0.0], [1.0, 1.0], [1.0 + 1e-7, -1e-7]):
        env.step({"flight": np.array(flight), "ris": np.arange(M) % C})
    # lists and integer-valued floats are valid phase indices
    env.step({"flight": [0.25, 0.5], "ris": [float(c % C) for c in range(M)]})
