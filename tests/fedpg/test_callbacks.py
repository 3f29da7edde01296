"""SB3 callbacks and the FedCallback hook points, custom rules plugged in through hooks and strategies."""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback, EvalCallback
from toy_envs import ToyHybridEnv

from sb3_fed import AggregationStrategy, FedCallback, FedCallbackList, FedPG, PersonalizationStrategy
from sb3_fed.callbacks import AggregationData, EpochData, LocalGradientsData
from sb3_fed.master import MasterStep
from sb3_fed.personalization import PersonalizationResult

TINY = dict(net_arch=[16, 16])


def _model(**kwargs) -> FedPG:
    defaults = dict(local_batch=(4, 6), master_batch=2, policy_kwargs=TINY, seed=0)
    defaults.update(kwargs)
    return FedPG("HybridMlpPolicy", [ToyHybridEnv] * 3, **defaults)


class Recorder(FedCallback):
    def __init__(self):
        super().__init__()
        self.events: list[tuple[str, object]] = []

    def _on_training_start(self):
        self.events.append(("training_start", None))

    def _on_rollout_start(self):
        self.events.append(("rollout_start", None))

    def _on_rollout_end(self):
        self.events.append(("rollout_end", None))

    def _on_local_gradients(self, data):
        self.events.append(("local_gradients", data))

    def _on_personalization(self, data):
        self.events.append(("personalization", data))

    def _on_aggregation(self, data):
        self.events.append(("aggregation", data))

    def _on_master_step(self, data):
        self.events.append(("master_step", data))

    def _on_epoch_end(self, data):
        self.events.append(("epoch_end", data))

    def _on_step(self):
        self.events.append(("step", None))
        return True

    def _on_training_end(self):
        self.events.append(("training_end", None))


def test_hooks_order_and_data():
    recorder = Recorder()
    model = _model()
    model.learn(total_traces=50, callback=recorder)
    names = [name for name, _ in recorder.events]
    assert names[0] == "training_start" and names[-1] == "training_end"
    epochs = names.count("epoch_end")
    assert epochs == model._n_epochs >= 2 and names.count("step") == epochs
    # one epoch, in the order of Algorithm 1, then SB3's on_step
    first = names[1 : names.index("step") + 1]
    n_master = first.count("master_step")
    assert first == [
        "rollout_start",
        "rollout_end",
        "local_gradients",
        "personalization",
        "aggregation",
        *["master_step"] * n_master,
        "epoch_end",
        "step",
    ]
    data = dict((name, d) for name, d in recorder.events if d is not None)
    grads = data["local_gradients"]
    assert isinstance(grads, LocalGradientsData) and grads.gradients.shape[0] == 3
    assert grads.gradients.shape[1] == sum(p.numel() for p in model.policy.parameters())
    assert len(grads.parameter_names) == len(list(model.policy.parameters()))
    assert isinstance(data["personalization"], PersonalizationResult)
    assert isinstance(data["aggregation"], AggregationData)
    assert isinstance(data["epoch_end"], EpochData) and data["epoch_end"].num_traces == model.num_traces
    steps = [d for name, d in recorder.events if name == "master_step"]
    assert all(isinstance(s, MasterStep) for s in steps)
    # the epoch's logged inner-loop length is the number of master steps the hook saw
    lengths = [d.metrics["fed/inner_loop_length"] for name, d in recorder.events if name == "epoch_end"]
    assert sum(lengths) == len(steps)


def test_on_epoch_end_false_stops_training():
    class Stop(FedCallback):
        def _on_epoch_end(self, data):
            return data.epoch < 2

    model = _model()
    model.learn(total_traces=10_000, callback=Stop())
    assert model._n_epochs == 2


def test_aggregation_replaced_through_a_hook():
    class ZeroMu(FedCallback):
        def _on_aggregation(self, data):
            data.mu = th.zeros_like(data.mu)

    model = _model(master=None)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_traces=30, callback=ZeroMu())
    # Adam with zero gradients from a fresh state does not move the global policy
    assert all(th.equal(a, b) for a, b in zip(before, model.policy.parameters()))


def test_personalization_replaced_through_a_hook():
    partitions = []

    class AllLocal(FedCallback):
        def _on_personalization(self, data):
            data.partition = np.full_like(data.partition, 7)  # clipped to Z - 1 = 2

        def _on_local_gradients(self, data):
            partitions.append(data.partition.copy())

    model = _model()
    model.learn(total_traces=60, callback=AllLocal())
    np.testing.assert_array_equal(partitions[0], [1, 1, 1])
    for partition in partitions[1:]:
        np.testing.assert_array_equal(partition, [2, 2, 2])


def test_gradients_replaced_through_a_hook_reach_the_strategies():
    class Custom(PersonalizationStrategy):
        def adjust(self, distances, distance_to_median, gradients):
            assert th.all(gradients[1] == 0.0)
            return np.array([0, 1, 0])

    class Zero(FedCallback):
        def _on_local_gradients(self, data):
            data.gradients = data.gradients.clone()
            data.gradients[1] = 0.0

    model = _model(personalization=Custom(e0=1))
    model.learn(total_traces=30, callback=Zero())
    np.testing.assert_array_equal(model._partition, [1, 2, 1])


def test_custom_aggregation_strategy():
    class Median(AggregationStrategy):
        calls = 0

        def __call__(self, gradients):
            Median.calls += 1
            return gradients.median(dim=0).values

    model = _model(aggregation=Median())
    model.learn(total_traces=30)
    assert Median.calls == model._n_epochs


def test_sb3_callback_list_and_fed_callback_list_forward_hooks():
    inner, other = Recorder(), Recorder()
    model = _model()
    model.learn(total_traces=30, callback=CallbackList([inner]))
    model.learn(total_traces=30, callback=[other])  # a list becomes a FedCallbackList
    assert any(name == "local_gradients" for name, _ in inner.events)
    assert any(name == "master_step" or name == "aggregation" for name, _ in other.events)
    assert isinstance(model._init_callback([other]), FedCallbackList)


def test_eval_and_checkpoint_callbacks(tmp_path):
    model = FedPG(
        "MlpPolicy", "CartPole-v1", n_nodes=2, local_batch=3, master_batch=2, policy_kwargs=TINY, seed=0
    )
    eval_cb = EvalCallback(
        gym.make("CartPole-v1"), n_eval_episodes=2, eval_freq=2, log_path=str(tmp_path), verbose=0, warn=False
    )
    ckpt = CheckpointCallback(save_freq=2, save_path=str(tmp_path / "ckpt"), name_prefix="fed")
    model.learn(total_traces=60, callback=[eval_cb, ckpt])
    assert eval_cb.n_calls == model._n_epochs and len(eval_cb.evaluations_results) == model._n_epochs // 2
    assert os.path.exists(tmp_path / "evaluations.npz")
    saved = sorted(os.listdir(tmp_path / "ckpt"))
    assert len(saved) == model._n_epochs // 2
    restored = FedPG.load(tmp_path / "ckpt" / saved[0], env="CartPole-v1")
    assert restored.n_nodes == 2


def test_progress_bar_and_plain_callback():
    class Plain(BaseCallback):
        def _on_step(self):
            return True

    model = _model()
    model.learn(total_traces=20, callback=Plain(), progress_bar=True)
    model.learn(total_timesteps=60, progress_bar=True)
    assert model.num_timesteps >= 60
