"""FedPG(faults=...): faulty nodes in process, robust aggregation through the model, errors, save/load."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from small_federation import reload_and_continue, small_model

from sb3_fed import FedCallback
from sb3_fed.aggregation import AGGREGATIONS


class _Seen(FedCallback):
    def __init__(self):
        super().__init__()
        self.gradients, self.nodes = [], []

    def _on_local_gradients(self, data):
        self.gradients.append(data.gradients.clone())

    def _on_epoch_end(self, data):
        self.nodes.append(
            sorted(
                int(k.rsplit("_", 1)[1]) for k in data.metrics if k.startswith("rollout/total_reward_node_")
            )
        )
        return True


def test_sign_flip_sends_minus_2_5_times_the_gradient():
    honest, faulty = _Seen(), _Seen()
    small_model().learn(total_traces=20, callback=honest)
    small_model(faults={2: "sign_flip"}, aggregation="median").learn(total_traces=20, callback=faulty)
    # same traces in epoch 1 (faults draw nothing from the model's generator before it)
    th.testing.assert_close(faulty.gradients[0][2], -2.5 * honest.gradients[0][2])
    th.testing.assert_close(faulty.gradients[0][[0, 1, 3, 4]], honest.gradients[0][[0, 1, 3, 4]])


def test_a_crashed_node_sends_nothing_and_keeps_its_partition():
    seen = _Seen()
    model = small_model(faults={4: "crash"})
    model.learn(total_traces=40, callback=seen)
    assert all(nodes == [0, 1, 2, 3] for nodes in seen.nodes)
    assert all(g.shape[0] == 4 for g in seen.gradients)
    assert model.partition[4] == 1  # e0: it never took part


def test_random_action_nodes_act_at_random_and_robust_rules_run():
    for rule in (name for name in AGGREGATIONS if name != "mean"):
        model = small_model(faults={0: "random_action"}, aggregation=rule)
        model.learn(total_traces=20)
        assert all(th.isfinite(p).all() for p in model.policy.parameters()), rule
    noisy = small_model(faults={3: "random_noise"}, aggregation="median")
    noisy.learn(total_traces=20)
    assert all(th.isfinite(p).all() for p in noisy.policy.parameters())


def test_bad_faults_raise_clear_errors():
    with pytest.raises(ValueError, match="unknown fault 'flip'"):
        small_model(faults={1: "flip"})
    with pytest.raises(ValueError, match=r"fault node must be an integer in \[0, 4\], got 7"):
        small_model(faults={7: "sign_flip"})
    with pytest.raises(ValueError, match="tolerates at most"):
        small_model(faults={0: "sign_flip", 1: "sign_flip", 2: "sign_flip"}, aggregation="median")
    with pytest.raises(ValueError, match="faults must be a dict"):
        small_model(faults=[1])


def test_save_load_with_faults_continues_exactly():
    model = small_model(faults={1: "random_noise"}, aggregation="median")
    model.learn(total_traces=20)
    reload_and_continue(model, 20)


def test_a_random_action_node_really_acts_at_random_on_the_batched_path():
    class Rewards(FedCallback):
        def __init__(self):
            super().__init__()
            self.rewards = []

        def _on_local_gradients(self, data):
            self.rewards.append(np.asarray(data.total_rewards).copy())

    a, b = Rewards(), Rewards()
    small_model().learn(total_traces=20, callback=a)
    small_model(faults={2: "random_action"}, aggregation="median").learn(total_traces=20, callback=b)
    assert a.rewards[0][2] != b.rewards[0][2]  # its traces came from uniform actions
    np.testing.assert_array_equal(a.rewards[0][[0, 1, 3, 4]], b.rewards[0][[0, 1, 3, 4]])


def test_only_the_random_action_node_leaves_the_batched_pass(monkeypatch):
    """The honest nodes stay in the batched pass: their first gradients equal a fault-free run's bit for bit."""
    from sb3_fed.gpomdp import GPOMDPEstimator

    autograd_nodes = []
    gradient = GPOMDPEstimator.gradient

    def spy(self, policy, batch, where, epoch):
        autograd_nodes.append(where)
        return gradient(self, policy, batch, where, epoch)

    clean, faulty = _Seen(), _Seen()
    small_model().learn(total_traces=1, callback=clean)
    monkeypatch.setattr(GPOMDPEstimator, "gradient", spy)
    small_model(faults={2: "random_action"}, aggregation="median").learn(total_traces=1, callback=faulty)
    assert autograd_nodes == ["node 2"]  # the master's steps take their own path
    honest = [0, 1, 3, 4]
    assert th.equal(clean.gradients[0][honest], faulty.gradients[0][honest])
    assert not th.equal(clean.gradients[0][2], faulty.gradients[0][2])
