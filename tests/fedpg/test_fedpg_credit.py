"""FedPG(credit=...): the factored credit through the model, the master, save/load and the errors."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch as th

import sagin_envs
from sb3_fed import FedCallback, FedPG, IndependentSVRPG
from sb3_fed.credit import FactoredCredit

SMALL = dict(n_users=2, n_elements=4, phase_levels=3, horizon=3)
TINY = dict(net_arch=[16, 8])


def _federation(seed: int = 0):
    return sagin_envs.make_federation(2, seed=seed, **SMALL)


def _model(cls=FedPG, **kwargs):
    defaults = dict(local_batch=4, master_batch=3, policy_kwargs=TINY, seed=0, credit="factored")
    defaults.update(kwargs)
    return cls("HybridMlpPolicy", _federation(), **defaults)


def test_factored_credit_reaches_the_nodes_and_the_master():
    model = _model(iw="per_step")
    assert isinstance(model.gpomdp.credit, FactoredCredit)
    assert model._master.estimator is model.gpomdp
    assert model.gpomdp.credit.components == ("flight", "ris")
    model.learn(total_traces=60)
    assert model.num_traces >= 60
    assert all(th.isfinite(p).all() for p in model.policy.parameters())


class _Gradients(FedCallback):
    def __init__(self):
        super().__init__()
        self.seen = []

    def _on_local_gradients(self, data):
        self.seen.append(data.gradients.clone())


def test_the_credit_rules_differ_on_the_same_traces():
    runs = {}
    for credit in ("joint", "factored", "factored-slot"):
        record = _Gradients()
        _model(credit=credit).learn(total_traces=8, callback=record)
        runs[credit] = record.seen[0]
    assert not th.allclose(runs["joint"], runs["factored"])
    assert not th.allclose(runs["factored"], runs["factored-slot"])


def test_factored_slot_credit_reaches_the_nodes_and_the_master():
    model = _model(credit="factored-slot")
    assert model.gpomdp.credit.rule == "factored-slot" and model.gpomdp.credit.dynamic_baseline == "slot"
    model.learn(total_traces=40)
    assert all(th.isfinite(p).all() for p in model.policy.parameters())
    assert model.gpomdp.to_config()["credit"] == "factored-slot"  # what a Flower client rebuilds it from


def test_factored_credit_is_refused_on_an_env_that_declares_nothing():
    with pytest.raises(ValueError, match=r"credit='factored'.*CartPole-v1.*action_dynamics"):
        FedPG("MlpPolicy", "CartPole-v1", n_nodes=2, credit="factored", policy_kwargs=TINY)


def test_unknown_credit_names_the_parameter():
    with pytest.raises(ValueError, match=r"credit must be one of \('joint', 'factored', 'factored-slot'\)"):
        _model(credit="per_component")


def test_factored_credit_with_a_local_learner_is_refused():
    from stable_baselines3 import A2C

    with pytest.raises(ValueError, match="credit='factored' applies to the native GPOMDP estimator only"):
        FedPG("MlpPolicy", "CartPole-v1", n_nodes=2, local_learner=A2C, credit="factored")


@pytest.mark.parametrize("cls", [FedPG, IndependentSVRPG])
def test_save_load_keeps_the_credit_and_continues_exactly(cls):
    model = _model(cls)
    model.learn(total_traces=16)
    buffer = io.BytesIO()
    model.save(buffer)
    buffer.seek(0)
    model.learn(total_traces=16, reset_num_timesteps=False)
    loaded = cls.load(buffer, env=_federation())
    assert loaded.credit == "factored" and isinstance(loaded.gpomdp.credit, FactoredCredit)
    loaded.learn(total_traces=16, reset_num_timesteps=False)
    for x, y in zip(model.policy.parameters(), loaded.policy.parameters()):
        np.testing.assert_array_equal(x.detach().numpy(), y.detach().numpy())
