"""BatchedVecEnv: SB3's VecEnv conventions over the natively batched SAGINVectorEnv."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3 import A2C
from stable_baselines3.common.vec_env import VecMonitor

from sagin_envs import SAGINVectorEnv
from sagin_envs.wrappers import FlattenHybridVectorAction
from sb3_fed.common.vec_env import BatchedVecEnv

SMALL = {"n_users": 3, "n_elements": 4, "phase_levels": 4, "horizon": 4}


def _flat_vec(num_envs: int) -> FlattenHybridVectorAction:
    return FlattenHybridVectorAction(SAGINVectorEnv(num_envs=num_envs, **SMALL))


def _boxes(rng: np.random.Generator, num_envs: int) -> np.ndarray:
    return rng.uniform(0.0, 1.0, size=(num_envs, 6)).astype(np.float32)


def test_spaces_and_attributes_are_the_vector_envs():
    venv = BatchedVecEnv(_flat_vec(3))
    assert venv.num_envs == 3
    assert venv.observation_space == spaces.Box(-1.0, 1.0, (venv.observation_space.shape[0],), np.float32)
    assert venv.action_space == spaces.Box(0.0, 1.0, (6,), np.float32)
    assert venv.get_attr("phase_levels") == [4, 4, 4] and venv.get_attr("num_envs", [0]) == [3]
    assert venv.env_is_wrapped(gym.Wrapper) == [False] * 3


def test_steps_follow_the_vector_env_and_reset_at_the_horizon():
    """Same seed, same actions: BatchedVecEnv gives the vector env's observations and rewards; at
    the horizon every copy is done, with its last observation and TimeLimit.truncated in the info,
    and the returned observation is the first one of the vector env's next episode."""
    venv = BatchedVecEnv(_flat_vec(3))
    plain = _flat_vec(3)
    venv.seed(21)
    obs = venv.reset()
    obs_p, _ = plain.reset(seed=21)
    np.testing.assert_array_equal(obs, obs_p)
    rng = np.random.default_rng(0)
    for t in range(SMALL["horizon"]):
        actions = _boxes(rng, 3)
        obs, rewards, dones, infos = venv.step(actions)
        obs_p, rewards_p, _, truncated_p, _ = plain.step(actions)
        assert rewards.dtype == np.float32
        np.testing.assert_array_equal(rewards, rewards_p.astype(np.float32))
        last = t == SMALL["horizon"] - 1
        np.testing.assert_array_equal(dones, truncated_p)
        assert dones.all() == last
        if not last:
            np.testing.assert_array_equal(obs, obs_p)
            assert infos == [{}, {}, {}]
    for info, final in zip(infos, obs_p):
        np.testing.assert_array_equal(info["terminal_observation"], final)
        assert info["TimeLimit.truncated"] is True
    # Gymnasium's NEXT_STEP autoreset: the vector env resets on the step after the last one
    first_p, reward_p, *_ = plain.step(_boxes(rng, 3))
    np.testing.assert_array_equal(reward_p, 0.0)
    np.testing.assert_array_equal(obs, first_p)


def test_seed_makes_resets_repeatable():
    venv = BatchedVecEnv(_flat_vec(2))
    assert venv.seed(5) == [5, 6]
    first = venv.reset()
    venv.step(_boxes(np.random.default_rng(1), 2))
    venv.seed(5)
    np.testing.assert_array_equal(venv.reset(), first)
    assert not np.array_equal(venv.reset(), first)  # an unseeded reset draws on


class _Countdown(gym.Env):
    """Episodes of ``length`` steps (a toy with per-copy lengths)."""

    observation_space = spaces.Box(0.0, 10.0, (1,), np.float32)
    action_space = spaces.Box(0.0, 1.0, (1,), np.float32)

    def __init__(self, length: int):
        self.length, self.t = length, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        return np.full(1, self.t, np.float32), 1.0, self.t >= self.length, False, {}


def test_copies_that_end_alone_are_refused():
    envs = gym.vector.SyncVectorEnv([lambda: _Countdown(2), lambda: _Countdown(3)])
    venv = BatchedVecEnv(envs)
    venv.reset()
    venv.step(np.zeros((2, 1), np.float32))
    with pytest.raises(RuntimeError, match=r"copies \[0\] of 2 ended their episode alone"):
        venv.step(np.zeros((2, 1), np.float32))
    with pytest.raises(TypeError, match="gymnasium VectorEnv"):
        BatchedVecEnv(_Countdown(2))


def test_terminated_episodes_are_not_time_limit_truncations():
    venv = BatchedVecEnv(gym.vector.SyncVectorEnv([lambda: _Countdown(2)] * 2))
    venv.reset()
    venv.step(np.zeros((2, 1), np.float32))
    obs, _, dones, infos = venv.step(np.zeros((2, 1), np.float32))
    assert dones.all() and [info["TimeLimit.truncated"] for info in infos] == [False, False]
    np.testing.assert_array_equal(obs, 0.0)  # the next episode's first observation
    np.testing.assert_array_equal(infos[1]["terminal_observation"], [2.0])


def test_stock_sb3_trains_on_it_with_vec_monitor():
    """A2C on VecMonitor(BatchedVecEnv): one rollout of n_steps = T per copy is one episode per copy."""
    venv = VecMonitor(BatchedVecEnv(_flat_vec(4)))
    model = A2C(
        "MlpPolicy", venv, n_steps=SMALL["horizon"], policy_kwargs=dict(net_arch=[8]), seed=0, device="cpu"
    )
    model.learn(total_timesteps=3 * 4 * SMALL["horizon"])
    assert model.num_timesteps == 48
    assert len(model.ep_info_buffer) == 12
    assert {episode["l"] for episode in model.ep_info_buffer} == {SMALL["horizon"]}
    assert all(episode["r"] > 0 for episode in model.ep_info_buffer)  # kbps summed over the slots
