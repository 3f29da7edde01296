"""save() / load(): every node's parameters, optimizer states, partition and RNG; exact continuation."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch as th
from toy_envs import ToyHybridEnv

from sb3_fed import FedCallback, FedPG, IndependentSVRPG

TINY = dict(net_arch=[16, 16])


def _env():
    return [ToyHybridEnv] * 3


def _model(cls=FedPG, **kwargs):
    defaults = dict(local_batch=(4, 6), master_batch=3, policy_kwargs=TINY, seed=0)
    if cls is FedPG:
        defaults.update(thresholds=(0.5, 1.0))
    defaults.update(kwargs)
    return cls("HybridMlpPolicy", _env(), **defaults)


def _state(model) -> dict:
    return {
        "policy": [p.detach().clone() for p in model.policy.parameters()],
        "nodes": [p.detach().clone() for node in model.node_policies for p in node.parameters()],
        "partition": np.array(model._partition),
        "num_traces": model.num_traces,
        "num_timesteps": model.num_timesteps,
        "epochs": model._n_epochs,
    }


def _assert_same(a: dict, b: dict) -> None:
    assert a["num_traces"] == b["num_traces"] and a["num_timesteps"] == b["num_timesteps"]
    assert a["epochs"] == b["epochs"]
    np.testing.assert_array_equal(a["partition"], b["partition"])
    assert all(th.equal(x, y) for x, y in zip(a["policy"], b["policy"]))
    assert all(th.equal(x, y) for x, y in zip(a["nodes"], b["nodes"]))


def _optimizer_states_equal(a: th.optim.Optimizer, b: th.optim.Optimizer) -> bool:
    sa, sb = a.state_dict()["state"], b.state_dict()["state"]
    if sa.keys() != sb.keys():
        return False
    return all(
        th.equal(sa[k][name], sb[k][name]) if th.is_tensor(sa[k][name]) else sa[k][name] == sb[k][name]
        for k in sa
        for name in sa[k]
    )


def test_save_load_restores_everything(tmp_path):
    model = _model()
    model.learn(total_traces=40)
    path = tmp_path / "fedpg.zip"
    model.save(path)
    loaded = FedPG.load(path, env=_env())
    _assert_same(_state(model), _state(loaded))
    assert _optimizer_states_equal(model.policy.optimizer, loaded.policy.optimizer)
    for a, b in zip(model.node_policies, loaded.node_policies):
        assert _optimizer_states_equal(a.optimizer, b.optimizer)
        assert len(a.optimizer.state_dict()["state"]) > 0  # the local updates created Adam state
    assert loaded._rng.bit_generator.state == model._rng.bit_generator.state
    assert loaded.thresholds == (0.5, 1.0) and loaded.local_batch == (4, 6)
    assert loaded.ep_info_buffer is not None


@pytest.mark.parametrize("cls", [FedPG, IndependentSVRPG])
def test_load_then_learn_continues_exactly(tmp_path, cls):
    # uninterrupted: 3 epochs in one learn() call (stopped by a callback)
    class StopAt(FedCallback):
        def __init__(self, epochs):
            super().__init__()
            self.epochs = epochs

        def _on_epoch_end(self, data):
            return data.epoch < self.epochs

    straight = _model(cls)
    straight.learn(total_traces=10_000, callback=StopAt(3))

    # interrupted: 1 epoch, save, load, 2 more epochs
    first = _model(cls)
    first.learn(total_traces=1)
    assert first._n_epochs == 1
    buffer = io.BytesIO()
    first.save(buffer)
    buffer.seek(0)
    resumed = cls.load(buffer, env=_env())
    resumed.learn(total_traces=10_000, callback=StopAt(3), reset_num_timesteps=False)
    _assert_same(_state(straight), _state(resumed))
    assert _optimizer_states_equal(straight.policy.optimizer, resumed.policy.optimizer)


def test_load_with_env_id_uses_saved_n_nodes_and_predicts_without_env(tmp_path):
    model = FedPG(
        "MlpPolicy", "CartPole-v1", n_nodes=2, local_batch=3, master_batch=2, policy_kwargs=TINY, seed=0
    )
    model.learn(total_traces=12)
    model.save(tmp_path / "cp")
    loaded = FedPG.load(tmp_path / "cp", env="CartPole-v1")
    assert loaded.n_nodes == 2 and loaded.env.n_nodes == 2
    obs = np.zeros(4, dtype=np.float32)
    no_env = FedPG.load(tmp_path / "cp.zip")
    assert no_env.env is None
    a, _ = model.predict(obs, deterministic=True, node=1)
    b, _ = no_env.predict(obs, deterministic=True, node=1)
    assert a == b
    with pytest.raises(ValueError, match="nodes"):
        FedPG.load(tmp_path / "cp.zip", env=["CartPole-v1"] * 3)
