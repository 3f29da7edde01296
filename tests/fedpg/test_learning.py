"""Learning checks (slow): FedPG learns CartPole-v1 with 10 federated nodes."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from sb3_fed import FedCallback, FedPG

pytestmark = pytest.mark.slow


class StopWhenSolved(FedCallback):
    """Stop once the mean total reward of the local traces is >= threshold for ``patience`` epochs."""

    def __init__(self, threshold: float = 490.0, patience: int = 3):
        super().__init__()
        self.threshold, self.patience = threshold, patience
        self.streak = 0
        self.rewards: list[float] = []
        self.solved_at: int | None = None

    def _on_epoch_end(self, data):
        reward = data.metrics["rollout/total_reward"]
        self.rewards.append(reward)
        self.streak = self.streak + 1 if reward >= self.threshold else 0
        if self.streak >= self.patience:
            self.solved_at = data.num_traces
            return False
        return True


def test_fedpg_np_learns_cartpole_with_10_nodes():
    """
    FedPG-NP, 10 CartPole-v1 nodes, B = 10 traces per node, b = 8, Adam lr 3e-3, net 32-32 Tanh.

    Budget: at most 8,000 traces (local and master). Measured with seed 0: the local traces'
    mean return is >= 490 for three epochs in a row at 5,656 traces (54 epochs, from about 24 in
    the first epochs), and the deterministic global policy then scores 500 +- 0 (the maximum) on
    20 fresh episodes. About 3 minutes on 2 CPU cores.
    """
    model = FedPG(
        "MlpPolicy",
        "CartPole-v1",
        n_nodes=10,
        personalization="none",
        local_batch=10,
        master_batch=8,
        learning_rate=3e-3,
        policy_kwargs=dict(net_arch=[32, 32]),
        seed=0,
    )
    solved = StopWhenSolved()
    model.learn(total_traces=8_000, callback=solved)
    assert np.mean(solved.rewards[:3]) < 50  # it starts from a random policy
    assert solved.solved_at is not None and solved.solved_at <= 8_000, solved.rewards[-10:]
    eval_env = Monitor(gym.make("CartPole-v1"))
    eval_env.reset(seed=123)
    mean_return, _ = evaluate_policy(model, eval_env, n_eval_episodes=20, deterministic=True)
    assert mean_return >= 475.0  # CartPole-v1's reward threshold
