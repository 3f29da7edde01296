"""PPO and A2C as FedPG local learners on 5 federated CartPole-v1 copies learn the task (slow tier).

Budgets are env steps of all 5 nodes together; the global policy is evaluated deterministically
on 20 episodes of a separately seeded CartPole-v1 (its maximum return is 500, "solved" is 475,
an untrained policy gets about 10-40).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from sb3_fed import FedPG


def _evaluate(policy) -> float:
    env = Monitor(gym.make("CartPole-v1"))
    env.reset(seed=1_000)
    mean, _ = evaluate_policy(policy, env, n_eval_episodes=20, deterministic=True)
    return float(mean)


def _fedpg(learner, learner_kwargs, seed: int = 0) -> FedPG:
    return FedPG(
        "MlpPolicy",
        "CartPole-v1",
        n_nodes=5,
        personalization="none",  # identical nodes: FedAvg of every layer (server_learning_rate=1)
        master=None,
        local_learner=learner,
        local_learner_kwargs=learner_kwargs,
        policy_kwargs=dict(net_arch=[64, 64]),
        seed=seed,
        device="cpu",
    )


@pytest.mark.slow
def test_ppo_local_learners_solve_cartpole():
    """
    PPO on each of 5 CartPole-v1 nodes (n_steps=256, batch_size=64, n_epochs=10, learning_rate=1e-3,
    net_arch=[64, 64]), FedAvg every round. Budget 60,000 env steps in all: 47 rounds of 256 steps
    per node, 12,032 per node. Measured: the global policy returns 500.0 +- 0 for seeds 0, 1 and 2
    (mean training return over the last 100 episodes 336 / 286 / 321); about 65 s on an idle
    2-core machine. The test asks for the solved level, 475.
    """
    model = _fedpg(PPO, dict(n_steps=256, batch_size=64, n_epochs=10, learning_rate=1e-3))
    untrained = _evaluate(model.policy)
    model.learn(total_timesteps=60_000)
    assert model.num_timesteps == 47 * 5 * 256
    trained = _evaluate(model.policy)
    assert untrained < 100
    assert trained >= 475, (untrained, trained)
    assert np.mean([episode["r"] for episode in model.ep_info_buffer]) > 200


@pytest.mark.slow
def test_a2c_local_learners_learn_cartpole():
    """
    A2C on each of 5 CartPole-v1 nodes (n_steps=16, learning_rate decaying linearly from 1e-3 to 0
    over the federated budget, net_arch=[64, 64]), FedAvg every round. Budget 60,000 env steps in
    all: 750 rounds of 16 steps per node. Measured: the global policy returns 460.0 / 472.6 / 480.9
    for seeds 0 / 1 / 2 (A2C is less steady than PPO: with a constant 1e-3, 403.6 / 487.7 / 174.1);
    about 100 s on an idle 2-core machine. The test asks for 400.
    """
    model = _fedpg(A2C, dict(n_steps=16, learning_rate=lambda progress: 1e-3 * progress))
    untrained = _evaluate(model.policy)
    model.learn(total_timesteps=60_000)
    assert model.num_timesteps == 60_000
    trained = _evaluate(model.policy)
    learner = model._local_learners.learners[0]
    assert learner.policy.optimizer.param_groups[0]["lr"] < 2e-6  # the schedule followed FedPG's budget
    assert untrained < 100
    assert trained >= 400, (untrained, trained)
