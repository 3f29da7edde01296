"""The single env ``SAGIN-Hotspot-v0``: Gymnasium API, seeding, episode end, info, slot timing."""

from __future__ import annotations

import copy
import math
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sagin_envs  # registers SAGIN-Hotspot-v0
from sagin_envs import HotspotProfile, SAGINHotspotEnv, SystemConfig
from sagin_envs.channel import ChannelModel

SMALL = {"n_users": 4, "n_elements": 16, "phase_levels": 8}


def _actions(env: gym.Env, n: int, seed: int) -> list[dict[str, np.ndarray]]:
    space = copy.deepcopy(env.action_space)
    space.seed(seed)
    return [space.sample() for _ in range(n)]


def _rollout(env: gym.Env, seed: int, actions: list[dict[str, np.ndarray]]) -> list[Any]:
    out: list[Any] = [env.reset(seed=seed)]
    for action in actions:
        out.append(env.step(action))
    return out


def _assert_same(a: Any, b: Any) -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for key in a:
            _assert_same(a[key], b[key])
    elif isinstance(a, tuple | list):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            _assert_same(x, y)
    else:
        np.testing.assert_array_equal(a, b)


# ------------------------------------------------------------------------------ check_env


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"n_users": 2, "n_elements": 6, "los": "upa", "handover": "elevation"},
        {**SMALL, "observation": "relative", "flight": "cartesian"},
        {"n_users": 1, "n_elements": 1, "phase_levels": 2, "ports": (1, 3), "link_budget": "physical"},
        {
            **SMALL,
            "fas_ratio": 1.0,
            "activation_prob": 0.0,
            "sampler": "reference",
            "render_mode": "rgb_array",
        },
    ],
)
def test_gymnasium_check_env_passes(kwargs: dict[str, Any]) -> None:
    env = gym.make("SAGIN-Hotspot-v0", **kwargs).unwrapped
    assert isinstance(env, SAGINHotspotEnv)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's warnings count as failures
        check_env(env, skip_render_check=kwargs.get("render_mode") is None)


def test_spaces_have_the_documented_shape() -> None:
    env = gym.make("SAGIN-Hotspot-v0")
    assert env.observation_space == gym.spaces.Box(-1.0, 1.0, (6 + 5 * 10,), np.float32)
    assert env.action_space["flight"] == gym.spaces.Box(0.0, 1.0, (2,), np.float32)
    assert env.action_space["ris"] == gym.spaces.MultiDiscrete([50] * 120)
    assert set(env.action_space.keys()) == {"flight", "ris"}


# ------------------------------------------------------------------------------- seeding


def test_reset_with_seed_is_deterministic() -> None:
    env_a = gym.make("SAGIN-Hotspot-v0", **SMALL, horizon=6)
    env_b = gym.make("SAGIN-Hotspot-v0", **SMALL, horizon=6)
    actions = _actions(env_a, 6, seed=0)
    first = _rollout(env_a, 123, actions)
    _assert_same(first, _rollout(env_b, 123, actions))
    _assert_same(first, _rollout(env_a, 123, actions))  # the same env, re-seeded


def test_different_seeds_differ() -> None:
    env = gym.make("SAGIN-Hotspot-v0", **SMALL, horizon=6)
    actions = _actions(env, 6, seed=0)
    a, b = _rollout(env, 1, actions), _rollout(env, 2, actions)
    assert not np.array_equal(a[0][1]["user_positions"], b[0][1]["user_positions"])
    rewards_a = np.array([step[1] for step in a[1:]])
    rewards_b = np.array([step[1] for step in b[1:]])
    assert not np.array_equal(rewards_a, rewards_b)
    # an unseeded reset continues the generator: a new episode, new users
    obs_next, _ = env.reset()
    assert not np.array_equal(obs_next, b[-1][0])


# --------------------------------------------------------------------------- episode end


@pytest.mark.parametrize("horizon", [1, 7])
def test_truncates_after_horizon_never_terminates(horizon: int) -> None:
    env = gym.make("SAGIN-Hotspot-v0", **SMALL, horizon=horizon)
    actions = _actions(env, horizon, seed=1)
    for episode in range(2):
        env.reset(seed=episode)
        for t, action in enumerate(actions):
            _, _, terminated, truncated, info = env.step(action)
            assert terminated is False
            assert truncated is (t == horizon - 1)
            assert info["t"] == t + 1
        with pytest.raises(RuntimeError, match="reset"):
            env.step(actions[0])


def test_default_horizon_is_30_slots() -> None:
    env = gym.make("SAGIN-Hotspot-v0")
    env.reset(seed=0)
    action = _actions(env, 1, seed=0)[0]
    flags = [env.step(action)[3] for _ in range(30)]
    assert flags == [False] * 29 + [True]
    with pytest.raises(RuntimeError):
        env.step(action)


def test_step_before_reset_raises() -> None:
    env = SAGINHotspotEnv(**SMALL)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(_actions(env, 1, seed=0)[0])


# ---------------------------------------------------------------------------------- info


def test_step_info_contents_and_reward() -> None:
    env = gym.make("SAGIN-Hotspot-v0", n_users=8, n_elements=32, horizon=12, activation_prob=0.6)
    config: SystemConfig = env.unwrapped.config
    k, h = config.n_users, config.n_ports
    _, reset_info = env.reset(seed=4)
    for key in ("user_positions", "fas", "active", "uav_position", "satellite_position"):
        assert key in reset_info
    np.testing.assert_array_equal(reset_info["uav_position"], [0.0, 0.0, 100.0])
    seen_fas = seen_non_fas = 0
    for action in _actions(env, 12, seed=4):
        _, reward, _, _, info = env.step(action)
        assert info["user_rates_bps"].shape == (k,) and info["user_rates_bps"].dtype == np.float64
        assert info["active"].shape == (k,) and info["active"].dtype == np.bool_
        assert info["fas"].shape == (k,) and info["fas"].dtype == np.bool_
        assert info["user_positions"].shape == (k, 3)
        assert info["uav_position"].shape == (3,) and info["satellite_position"].shape == (3,)
        assert info["ports"].shape == (k,) and np.issubdtype(info["ports"].dtype, np.integer)
        assert isinstance(info["mean_rate_bps"], float)
        # users on the ground inside the area, fixed within the episode
        np.testing.assert_array_equal(info["user_positions"], reset_info["user_positions"])
        np.testing.assert_array_equal(info["fas"], reset_info["fas"])
        assert np.all(info["user_positions"][:, 2] == 0.0)
        assert np.all(np.abs(info["user_positions"][:, :2]) <= np.asarray(config.area))
        # ports: -1 for single-antenna users, a valid port index for FAS users
        assert np.all(info["ports"][~info["fas"]] == -1)
        assert np.all((info["ports"][info["fas"]] >= 0) & (info["ports"][info["fas"]] < h))
        seen_fas += info["fas"].sum()
        seen_non_fas += (~info["fas"]).sum()
        # rates: > 0 when active, exactly 0 otherwise; mean over the active users; kbps reward
        rates, active = info["user_rates_bps"], info["active"]
        assert np.all(rates[active] > 0) and np.all(rates[~active] == 0.0)
        expected_mean = rates[active].mean() if active.any() else 0.0
        assert info["mean_rate_bps"] == pytest.approx(expected_mean, rel=1e-12)
        assert reward == pytest.approx(info["mean_rate_bps"] / 1e3, rel=1e-12)
        assert isinstance(reward, float) and math.isfinite(reward)
    assert seen_fas > 0 and seen_non_fas > 0  # both kinds of users were exercised


def test_observation_layout_and_previous_uav_position() -> None:
    """obs after a step holds p^R of that step (the next slot's "previous" position), nu and q."""
    env = gym.make("SAGIN-Hotspot-v0", **SMALL, horizon=10)
    config: SystemConfig = env.unwrapped.config
    area = np.array([*config.area, config.uav_altitude])
    obs, info = env.reset(seed=7)
    np.testing.assert_allclose(obs[3:6], [0.0, 0.0, 1.0])
    flight = np.array([0.125, 1.0], dtype=np.float32)  # 45 degrees, v_max
    ris = np.zeros(config.n_elements, dtype=np.int64)
    position = np.array([0.0, 0.0, config.uav_altitude])
    observed_active = info["active"]
    for _ in range(config.horizon):
        users = obs[6:].reshape(config.n_users, 5)
        np.testing.assert_allclose(
            users[:, 0] * config.area[0], info["user_positions"][:, 0], rtol=1e-6, atol=1e-3
        )
        np.testing.assert_allclose(
            users[:, 1] * config.area[1], info["user_positions"][:, 1], rtol=1e-6, atol=1e-3
        )
        np.testing.assert_array_equal(users[:, 3].astype(bool), observed_active)
        np.testing.assert_array_equal(users[:, 4].astype(bool), info["fas"])
        satellite_seen = obs[0:3]
        obs, _, _, _, info = env.step({"flight": flight, "ris": ris})
        position = position + config.v_max * np.array([math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0])
        np.testing.assert_allclose(info["uav_position"], position, atol=1e-6)
        np.testing.assert_allclose(obs[3:6] * area, position, rtol=1e-6, atol=1e-4)
        # the slot played is the one observed before the action: its activations and satellite
        np.testing.assert_array_equal(info["active"], observed_active)
        assert satellite_seen[0] * config.area[0] == pytest.approx(info["satellite_position"][0], abs=1e-3)
        assert satellite_seen[2] * config.satellite_altitude == pytest.approx(
            info["satellite_position"][2], rel=1e-6
        )
        observed_active = obs[6:].reshape(config.n_users, 5)[:, 3].astype(bool)


def test_relative_observation_appends_the_active_users_offsets() -> None:
    """observation="relative": the paper's s[t] unchanged, then nu_k (p^U_k - p^R[t-1]) / area per axis."""
    paper = gym.make("SAGIN-Hotspot-v0", **SMALL, horizon=6)
    relative = gym.make("SAGIN-Hotspot-v0", **SMALL, horizon=6, observation="relative")
    config: SystemConfig = relative.unwrapped.config
    k = config.n_users
    assert relative.observation_space.shape == (6 + 7 * k,)
    obs_p, _ = paper.reset(seed=3)
    obs_r, info = relative.reset(seed=3)
    action = {"flight": np.array([0.3, 0.8], dtype=np.float32), "ris": np.zeros(config.n_elements, np.int64)}
    for _ in range(config.horizon):
        np.testing.assert_array_equal(obs_r[: 6 + 5 * k], obs_p)
        uav = obs_r[3:5] * np.asarray(config.area)  # p^R[t-1], as observed
        active = obs_r[6 : 6 + 5 * k].reshape(k, 5)[:, 3] > 0.5  # nu[t] of the slot observed
        expected = (info["user_positions"][:, :2] - uav) / np.asarray(config.area) * active[:, None]
        offsets = obs_r[6 + 5 * k :].reshape(k, 2)
        np.testing.assert_allclose(offsets, np.clip(expected, -1, 1), rtol=0, atol=1e-5)
        assert not offsets[~active].any()  # an inactive user's offset is 0
        assert active.any() and offsets[active].any()
        obs_p, *_ = paper.step(action)
        obs_r, _, _, _, info = relative.step(action)
    vec = sagin_envs.SAGINVectorEnv(3, **SMALL, observation="relative")
    assert vec.single_observation_space.shape == (6 + 7 * k,)
    assert vec.reset(seed=0)[0].shape == (3, 6 + 7 * k)


def test_offset_scale_reads_the_offsets_on_a_length_and_keeps_far_users_directions() -> None:
    """offset_scale=L: each active user's offset d enters as d / max(L, |d|), nothing else changes."""
    plain = gym.make("SAGIN-Hotspot-v0", **SMALL, horizon=6, observation="relative")
    near = gym.make("SAGIN-Hotspot-v0", **SMALL, horizon=6, observation="relative", offset_scale=150.0)
    config: SystemConfig = near.unwrapped.config
    k = config.n_users
    assert near.observation_space.shape == plain.observation_space.shape == (6 + 7 * k,)
    obs_p, _ = plain.reset(seed=5)
    obs_n, info = near.reset(seed=5)
    action = {"flight": np.array([0.9, 0.6], dtype=np.float32), "ris": np.zeros(config.n_elements, np.int64)}
    lengths = []
    for _ in range(config.horizon):
        np.testing.assert_array_equal(obs_n[: 6 + 5 * k], obs_p[: 6 + 5 * k])
        active = obs_n[6 : 6 + 5 * k].reshape(k, 5)[:, 3] > 0.5
        d = info["user_positions"][:, :2] - near.unwrapped.simulator.uav[0, :2]
        length = np.linalg.norm(d, axis=-1)
        expected = d / np.maximum(length, 150.0)[:, None] * active[:, None]
        offsets = obs_n[6 + 5 * k :].reshape(k, 2)
        np.testing.assert_allclose(offsets, expected, rtol=0, atol=1e-6)
        np.testing.assert_allclose(
            np.linalg.norm(offsets[active & (length > 150.0)], axis=-1), 1.0, atol=1e-6
        )
        lengths += list(length[active])
        obs_p, *_ = plain.step(action)
        obs_n, _, _, _, info = near.step(action)
    assert min(lengths) < 150.0 < max(lengths)  # both sides of L were checked
    check_env(near.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("los", ["ones", "upa"])
def test_slot_rate_uses_position_after_the_move(los: str) -> None:
    """Replay the env's generator: the slot's rates are those at p^R[t] (after the move), not p^R[t-1]."""
    env = SAGINHotspotEnv(**SMALL, los=los, fas_ratio=0.5, activation_prob=1.0)
    env.reset(seed=11)
    sim = env.simulator
    config = env.config
    model = ChannelModel(config)
    for action in _actions(env, 5, seed=3):
        action["flight"][1] = 1.0  # always a full v_max move
        before = sim.uav[0].copy()
        satellite, fading = np.array(sim.satellite), sim.lr_fading.copy()
        users, fas, active = sim.users.copy(), sim.fas.copy(), sim.active.copy()
        replay = copy.deepcopy(env.np_random)
        _, _, _, _, info = env.step(action)
        theta = 2 * math.pi * float(action["flight"][0])
        after = before + config.v_max * np.array([math.cos(theta), math.sin(theta), 0.0])
        np.testing.assert_allclose(info["uav_position"], after, atol=1e-4)  # far from the edges
        phase = np.exp(2j * np.pi * action["ris"] / config.phase_levels)[None, :]

        def rates_at(position: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
            uav = position[None, :]
            weights = model.lr_channel(satellite, uav, fading) * phase  # noqa: B023
            gains, ports = model.best_port(model.port_gains(rng, weights, uav, users), fas)  # noqa: B023
            return np.where(active, model.rate(gains), 0.0)[0], ports[0]  # noqa: B023

        expected, ports = rates_at(info["uav_position"], copy.deepcopy(replay))
        np.testing.assert_allclose(info["user_rates_bps"], expected, rtol=1e-10)
        np.testing.assert_array_equal(info["ports"], ports)
        stale, _ = rates_at(before, copy.deepcopy(replay))
        assert not np.allclose(stale, expected, rtol=1e-6)


# ---------------------------------------------------------------------------- arguments


def test_profile_and_config_arguments() -> None:
    profile = HotspotProfile(center=(200.0, -150.0), spread=(5.0, 5.0), fas_ratio=1.0, activation_prob=1.0)
    env = gym.make("SAGIN-Hotspot-v0", **SMALL, profile=profile)
    _, info = env.reset(seed=0)
    assert np.all(info["fas"]) and np.all(info["active"])
    np.testing.assert_allclose(info["user_positions"][:, :2].mean(axis=0), [200.0, -150.0], atol=10.0)

    centres = iter([(-300.0, 0.0), (300.0, 0.0)])

    def sampler(rng: np.random.Generator) -> HotspotProfile:
        return HotspotProfile(center=next(centres), spread=(1.0, 1.0))

    env = SAGINHotspotEnv(**SMALL, profile=sampler)
    _, first = env.reset(seed=0)
    _, second = env.reset(seed=0)
    assert first["user_positions"][:, 0].mean() == pytest.approx(-300.0, abs=5.0)
    assert second["user_positions"][:, 0].mean() == pytest.approx(300.0, abs=5.0)

    base = SystemConfig(n_users=3, n_elements=8, horizon=4)
    env = SAGINHotspotEnv(config=base, horizon=2)
    assert env.config.n_users == 3 and env.config.horizon == 2
    assert env.observation_space.shape == (6 + 5 * 3,)


def test_render_rgb_array() -> None:
    env = gym.make("SAGIN-Hotspot-v0", **SMALL, horizon=3, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    env.step(_actions(env, 1, seed=0)[0])
    frame2 = env.render()
    for f in (frame, frame2):
        assert isinstance(f, np.ndarray) and f.dtype == np.uint8 and f.ndim == 3 and f.shape[2] == 3
    env.close()
