"""Stock SB3 algorithms on ``SAGIN-Hotspot-v0`` through the hybrid-action wrappers.

The learning check uses a reduced problem (M = 8 elements, C = 8 levels, K = 5 users; the
env's physics and defaults otherwise untouched) so that PPO learns in about 20k steps.

A note on what "learning" means here. With the paper's all-ones LoS, any constant phase
vector is optimal, and an untrained SB3 Gaussian policy has mean about 0, which the
[0, 1] Box clips to phase index 0 for every element: the untrained *deterministic*
policy is already the aligned-phase policy. So the test checks what PPO optimises, the
*stochastic* policy's rate, against both the random policy and the untrained policy,
and checks the deployed (deterministic) policy against the random one.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.env_util import make_vec_env

import sagin_envs  # noqa: F401  (registers SAGIN-Hotspot-v0)
from sagin_envs.wrappers import DiscretizeHybridAction, FlattenHybridAction

REDUCED = {"n_elements": 8, "phase_levels": 8, "n_users": 5}
#: PPO settings found once on seeds 0-3 (all passed with the margins below); only the env size is reduced
PPO_KWARGS = {"n_steps": 300, "batch_size": 60, "n_epochs": 20, "learning_rate": 1e-3, "gamma": 0.5}
BUDGET = 20_000
EVAL_EPISODES = 20
EVAL_SEED = 10_000  # evaluation episodes use seeds outside training's


def mean_rate(env: gym.Env, policy: Callable[[np.ndarray], object], episodes: int = EVAL_EPISODES) -> float:
    """Mean reward per slot (kbps) of ``policy`` over seeded evaluation episodes."""
    rates = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED + episode)
        env.action_space.seed(EVAL_SEED + episode)
        total, steps, done = 0.0, 0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            total, steps, done = total + reward, steps + 1, terminated or truncated
        rates.append(total / steps)
    return float(np.mean(rates))


@pytest.mark.slow
def test_ppo_with_flatten_beats_random_policy():
    """Measured (seed 0, CPU, one torch thread), mean rate per slot in kbps: random 0.44;
    untrained PPO 1.21 stochastic / 2.67 deterministic; after 20k steps 2.41 stochastic /
    2.55 deterministic; aligned-hover reference 2.67. Learning takes 30-40 s on two cores.
    Seeds 1-3 gave trained stochastic rates 2.20-2.37 against untrained 1.13-1.17."""
    plain = gym.make("SAGIN-Hotspot-v0", **REDUCED)
    random_rate = mean_rate(plain, lambda obs: plain.action_space.sample())  # the env's random policy

    env = FlattenHybridAction(gym.make("SAGIN-Hotspot-v0", **REDUCED))
    model = PPO("MlpPolicy", env, seed=0, device="cpu", **PPO_KWARGS)
    eval_env = FlattenHybridAction(gym.make("SAGIN-Hotspot-v0", **REDUCED))

    def stochastic(obs):
        return model.predict(obs, deterministic=False)[0]

    def deterministic(obs):
        return model.predict(obs, deterministic=True)[0]

    untrained = mean_rate(eval_env, stochastic)
    model.learn(BUDGET)
    trained = mean_rate(eval_env, stochastic)
    trained_deterministic = mean_rate(eval_env, deterministic)

    assert 0.3 < random_rate < 0.7
    assert trained > 1.5 * untrained, (trained, untrained)
    assert trained > 3.0 * random_rate, (trained, random_rate)
    assert trained_deterministic > 3.0 * random_rate, (trained_deterministic, random_rate)


@pytest.mark.parametrize("algo", [PPO, A2C])
def test_discretize_smoke_two_rollouts(algo):
    """PPO and A2C with their MultiDiscrete policies run two rollouts at paper size (M = 120, C = 50)."""
    env = DiscretizeHybridAction(gym.make("SAGIN-Hotspot-v0"))
    kwargs = {"batch_size": 30, "n_epochs": 1} if algo is PPO else {}
    model = algo("MlpPolicy", env, n_steps=30, seed=0, device="cpu", **kwargs)
    model.learn(60)
    assert model.num_timesteps == 60
    assert len(model.ep_info_buffer) == 2  # two 30-slot episodes, recorded by SB3's Monitor
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs)
    assert env.action_space.contains(action)
    env.step(action)


def test_flatten_ppo_smoke_two_rollouts_vectorised():
    """PPO with FlattenHybridAction through SB3's make_vec_env (two DummyVecEnv copies)."""
    vec = make_vec_env(
        "SAGIN-Hotspot-v0", n_envs=2, seed=0, wrapper_class=FlattenHybridAction, env_kwargs=REDUCED
    )
    model = PPO("MlpPolicy", vec, n_steps=30, batch_size=30, n_epochs=1, seed=0, device="cpu")
    model.learn(120)
    assert model.num_timesteps == 120
    assert len(model.ep_info_buffer) == 4
    assert all(info["l"] == 30 for info in model.ep_info_buffer)
