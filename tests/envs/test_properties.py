"""Invariants of the env for arbitrary valid action sequences (hypothesis property tests).

- the UAV stays inside the area (C1, C2), at its altitude, and moves at most v_max per slot (C3);
- rates are >= 0 and exactly 0 for inactive users; a slot without active users gives reward 0;
  rewards are never NaN;
- every observation lies inside the observation space.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sagin_envs import SAGINHotspotEnv, SAGINVectorEnv, SystemConfig
from sagin_envs.geometry import fly

N_ELEMENTS, PHASE_LEVELS, HORIZON = 6, 5, 8

unit = st.floats(0.0, 1.0, allow_nan=False, allow_infinity=False)
flight = st.tuples(unit, unit)
ris = st.lists(st.integers(0, PHASE_LEVELS - 1), min_size=N_ELEMENTS, max_size=N_ELEMENTS)
action_sequence = st.lists(st.tuples(flight, ris), min_size=1, max_size=HORIZON)
probability = st.one_of(st.just(0.0), st.just(1.0), unit)


def _action(step: tuple[tuple[float, float], list[int]]) -> dict[str, np.ndarray]:
    (yaw, distance), phases = step
    return {"flight": np.array([yaw, distance], dtype=np.float32), "ris": np.array(phases, dtype=np.int64)}


@settings(max_examples=100, deadline=None, derandomize=True)
@given(
    actions=action_sequence,
    seed=st.integers(0, 2**31 - 1),
    start=st.tuples(st.floats(-30.0, 30.0), st.floats(-20.0, 20.0)),
    activation_prob=probability,
    fas_ratio=probability,
    los=st.sampled_from(["ones", "upa"]),
    link_budget=st.sampled_from(["paper", "physical"]),
)
def test_single_env_invariants(actions, seed, start, activation_prob, fas_ratio, los, link_budget) -> None:
    # a small area (30 m x 20 m half-widths) so that random flights hit the edges often
    env = SAGINHotspotEnv(
        n_users=3,
        n_elements=N_ELEMENTS,
        phase_levels=PHASE_LEVELS,
        horizon=HORIZON,
        area=(30.0, 20.0),
        uav_start=start,
        activation_prob=activation_prob,
        fas_ratio=fas_ratio,
        los=los,
        link_budget=link_budget,
    )
    config = env.config
    obs, info = env.reset(seed=seed)
    assert env.observation_space.contains(obs)
    previous = info["uav_position"]
    for step in actions:
        obs, reward, terminated, _, info = env.step(_action(step))
        assert env.observation_space.contains(obs), obs
        position = info["uav_position"]
        assert abs(position[0]) <= config.area[0] and abs(position[1]) <= config.area[1]
        assert position[2] == config.uav_altitude
        assert math.hypot(*(position[:2] - previous[:2])) <= config.v_max + 1e-9
        previous = position
        rates, active = info["user_rates_bps"], info["active"]
        assert np.all(np.isfinite(rates)) and np.all(rates >= 0.0)
        assert np.all(rates[~active] == 0.0)
        assert math.isfinite(reward) and reward >= 0.0 and not terminated
        if not active.any():
            assert reward == 0.0 and info["mean_rate_bps"] == 0.0
        if activation_prob == 0.0:
            assert not active.any() and reward == 0.0


@settings(max_examples=15, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), steps=st.integers(1, HORIZON))
def test_no_active_user_gives_zero_reward(seed: int, steps: int) -> None:
    env = SAGINHotspotEnv(n_users=4, n_elements=N_ELEMENTS, phase_levels=PHASE_LEVELS, activation_prob=0.0)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    for _ in range(steps):
        _, reward, _, _, info = env.step(env.action_space.sample())
        assert reward == 0.0 and info["mean_rate_bps"] == 0.0
        assert np.all(info["user_rates_bps"] == 0.0) and not info["active"].any()


@settings(max_examples=100, deadline=None, derandomize=True)
@given(
    xy=st.tuples(st.floats(-500.0, 500.0), st.floats(-500.0, 500.0)),
    yaw=unit,
    distance=unit,
    v_max=st.floats(0.0, 50.0),
)
def test_fly_is_the_paper_kinematics_clipped_to_the_area(xy, yaw, distance, v_max) -> None:
    config = SystemConfig(v_max=v_max)
    position = np.array([[xy[0], xy[1], config.uav_altitude]])
    moved = fly(position, np.array([[yaw, distance]]), config)[0]
    theta = 2 * math.pi * yaw
    free = position[0] + v_max * distance * np.array([math.cos(theta), math.sin(theta), 0.0])
    expected = np.array([np.clip(free[0], -500, 500), np.clip(free[1], -500, 500), config.uav_altitude])
    np.testing.assert_allclose(moved, expected, atol=1e-9)
    assert math.hypot(*(moved[:2] - position[0, :2])) <= v_max * distance + 1e-9


@settings(max_examples=25, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), activation_prob=probability, steps=st.integers(1, 2 * HORIZON + 2))
def test_vector_env_invariants(seed: int, activation_prob: float, steps: int) -> None:
    env = SAGINVectorEnv(
        num_envs=5,
        n_users=3,
        n_elements=N_ELEMENTS,
        phase_levels=PHASE_LEVELS,
        horizon=HORIZON,
        area=(30.0, 20.0),
        activation_prob=activation_prob,
    )
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    assert env.observation_space.contains(obs)
    for _ in range(steps):
        obs, reward, terminated, _, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        assert np.all(np.isfinite(reward)) and np.all(reward >= 0.0) and not terminated.any()
        if "user_rates_bps" in info:  # not an autoreset step
            assert np.all(info["user_rates_bps"][~info["active"]] == 0.0)
            assert np.all(reward[~info["active"].any(axis=1)] == 0.0)
            assert np.all(np.abs(info["uav_position"][:, 0]) <= 30.0)
            assert np.all(np.abs(info["uav_position"][:, 1]) <= 20.0)
