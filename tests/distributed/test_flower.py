"""The Flower federation: record conversions, the node's side, and run_simulation against in-process FedPG."""

from __future__ import annotations

import logging
import os

import numpy as np
import pytest
import torch as th

os.environ["FLWR_TELEMETRY_ENABLED"] = "0"
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
os.environ.setdefault("RAY_ACCEL_ENV_VAR_OVERRIDE_ON_ZERO", "0")
pytest.importorskip("flwr")

from flwr.app import ArrayRecord

from sb3_fed.callbacks import FedCallback
from sb3_fed.distributed.flower import (
    FlowerSettings,
    SatelliteFederation,
    run_config_for,
    run_flower_simulation,
)
from sb3_fed.distributed.flower.client_app import UAVNode
from sb3_fed.distributed.flower.records import (
    optimizer_to_records,
    record_to_state_dict,
    record_to_statistics,
    record_to_tensor,
    records_to_optimizer_state,
    state_dict_to_record,
    statistics_to_record,
    tensor_to_record,
)
from sb3_fed.distributed.flower.server_app import LOGGER
from sb3_fed.experiments.grid import RunSpec
from sb3_fed.experiments.runner import make_run_federation
from sb3_fed.fedpg import FedPG

pytestmark = pytest.mark.flower

# a trace budget the rounds do not reach, so both sides stop on the epoch count
SPEC = RunSpec.from_budget("fedpg-ap", "test", seed=3, total_traces=1000)
ROUNDS = 4


class _Epochs(FedCallback):
    """Stops after ``epochs`` epochs and keeps each epoch's total reward and partition."""

    def __init__(self, epochs: int):
        super().__init__()
        self.epochs = epochs
        self.rewards: list[float] = []
        self.partitions: list[list[int]] = []

    def _on_epoch_end(self, data) -> bool:
        self.rewards.append(data.metrics["rollout/total_reward"])
        self.partitions.append([data.metrics[f"fed/partition_node_{n}"] for n in range(SPEC.n_hotspots)])
        return data.epoch < self.epochs

    def _on_step(self) -> bool:
        return True


def _in_process(spec: RunSpec, epochs: int) -> tuple[FedPG, _Epochs]:
    """FedPG as build_model makes it, with node_seeding='per_node', trained in this process."""
    model = FedPG(
        "HybridMlpPolicy",
        make_run_federation(spec),
        e0=spec.e0,
        thresholds=spec.thresholds,
        threshold_mode=spec.threshold_mode,
        personalization="adaptive",
        local_batch=spec.local_batch,
        master_batch=spec.master_batch,
        learning_rate=spec.learning_rate,
        gamma=spec.gamma,
        policy_kwargs=dict(net_arch=list(spec.net_arch)),
        seed=spec.seed,
        device="cpu",
        node_seeding="per_node",
    )
    recorder = _Epochs(epochs)
    model.learn(total_traces=spec.total_traces, callback=recorder)
    return model, recorder


# --- records -----------------------------------------------------------------------------------


def test_state_dict_round_trip_is_exact():
    model = FedPG("HybridMlpPolicy", make_run_federation(SPEC), policy_kwargs=dict(net_arch=[8, 8]), seed=0)
    state = model.policy.state_dict()
    back = record_to_state_dict(state_dict_to_record(state))
    assert list(back) == list(state)
    for name, tensor in state.items():
        assert back[name].dtype == tensor.dtype and th.equal(back[name], tensor)


def test_tensor_round_trip_is_exact():
    for tensor in (th.randn(37), th.arange(5, dtype=th.int64), th.tensor(2.5)):
        back = record_to_tensor(tensor_to_record(tensor))
        assert back.dtype == tensor.dtype and back.shape == tensor.shape and th.equal(back, tensor)


def test_optimizer_round_trip_continues_exactly():
    th.manual_seed(0)
    net = th.nn.Linear(4, 3)
    opt = th.optim.Adam(net.parameters(), lr=1e-2, eps=1e-5)
    for _ in range(3):
        net(th.randn(2, 4)).sum().backward()
        opt.step()
        opt.zero_grad()
    tensors, groups = optimizer_to_records(opt)
    assert isinstance(tensors, ArrayRecord)
    twin = th.nn.Linear(4, 3)
    twin.load_state_dict(net.state_dict())
    twin_opt = th.optim.Adam(twin.parameters(), lr=1.0)
    state = records_to_optimizer_state(tensors, groups)
    assert state["state"][0]["step"].shape == opt.state_dict()["state"][0]["step"].shape
    twin_opt.load_state_dict(state)
    assert twin_opt.param_groups[0]["lr"] == 1e-2 and twin_opt.param_groups[0]["betas"] == (0.9, 0.999)
    x = th.randn(2, 4)
    for module, optimizer in ((net, opt), (twin, twin_opt)):
        module(x).sum().backward()
        optimizer.step()
    for a, b in zip(net.parameters(), twin.parameters()):
        assert th.equal(a, b)


def test_statistics_round_trip_and_client_report_match_the_federation():
    federation = make_run_federation(SPEC)
    settings = FlowerSettings.from_run_config(run_config_for(SPEC))
    for node, expected in enumerate(federation.node_statistics()):
        assert record_to_statistics(statistics_to_record(expected)) == expected
        assert UAVNode(settings, node).statistics() == expected


def test_satellite_virtual_env_matches_the_federation():
    federation = make_run_federation(SPEC)
    satellite = SatelliteFederation(federation.node_statistics(), SPEC.env_kwargs)
    ours, theirs = satellite.make_virtual_vec_env(3), federation.make_virtual_vec_env(3)
    obs_a, _ = ours.reset(seed=11)
    obs_b, _ = theirs.reset(seed=11)
    np.testing.assert_array_equal(obs_a, obs_b)
    action = ours.action_space.sample()
    np.testing.assert_array_equal(ours.step(action)[0], theirs.step(action)[0])
    with pytest.raises(RuntimeError, match="does not sample"):
        satellite.make_vec_env(0, 2)


def test_settings_validate():
    settings = FlowerSettings.from_run_config({"budget": "test", "seed": 2, "drop-out": "1:2, 0:3"})
    assert settings.spec.seed == 2 and settings.n_nodes == 3
    assert settings.drops_out(1, 2) and settings.drops_out(0, 3) and not settings.drops_out(1, 3)
    assert FlowerSettings.from_run_config(run_config_for(SPEC)).spec == SPEC
    with pytest.raises(ValueError, match="unknown run config keys"):
        FlowerSettings.from_run_config({"rounds": 3})
    with pytest.raises(ValueError, match="does not run on Flower"):
        FlowerSettings.from_run_config({"method": "ppo-local"})
    with pytest.raises(ValueError, match="drop-out"):
        FlowerSettings.from_run_config({"drop-out": "1-2"})


# --- run_simulation ----------------------------------------------------------------------------


def test_simulation_matches_in_process_fedpg_exactly(tmp_path):
    run = run_flower_simulation(SPEC, num_supernodes=3, output_dir=tmp_path, num_rounds=ROUNDS)
    assert run.missing == {}
    server = run.load_model()
    reference, epochs = _in_process(SPEC, ROUNDS)
    assert server._n_epochs == reference._n_epochs == ROUNDS
    # Same seeds, same code, one torch thread each side: bit for bit, not within a tolerance
    for (name, a), (_, b) in zip(server.policy.state_dict().items(), reference.policy.state_dict().items()):
        assert th.equal(a, b), name
    np.testing.assert_array_equal(server._partition, reference._partition)
    assert (server.num_traces, server.num_timesteps) == (reference.num_traces, reference.num_timesteps)
    assert [float(row["total_reward"]) for row in run.metrics] == epochs.rewards
    assert [[int(row[f"partition_node_{n}"]) for n in range(3)] for row in run.metrics] == epochs.partitions


def test_the_options_beyond_the_paper_run_on_flower_as_in_process(tmp_path):
    # the nodes build the spec's policy (linear head, its gain, the tied phase vector with its
    # slower element offsets, Adam's settings) and the env's options (the offsets on 50 m too), so the server's state matches the
    # in-process run bit for bit
    from sb3_fed.distributed.flower.server_app import build_federated_model

    spec = SPEC.replace(
        credit="factored-slot",
        head_gain=0.5,
        phase_logits="tied",
        phase_lr_scale=50.0,
        element_lr_scale=0.2,
        adam_betas=(0.5, 0.999),
        env_kwargs={
            **SPEC.env_kwargs,
            "flight": "cartesian",
            "observation": "relative",
            "offset_scale": 50.0,
        },
    )
    run = run_flower_simulation(spec, num_supernodes=3, output_dir=tmp_path, num_rounds=2)
    assert run.missing == {}
    server = run.load_model()
    reference = build_federated_model(spec, make_run_federation(spec))
    reference.learn(total_traces=spec.total_traces, callback=_Epochs(2))
    assert server.policy.phase_logits_source == "tied" and server._n_epochs == reference._n_epochs == 2
    assert server.policy.element_lr_scale == 0.2 and len(server.policy.optimizer.param_groups) == 3
    assert float(server.policy.phase_shared_logits.detach().abs().max()) > 0
    for (name, a), (_, b) in zip(server.policy.state_dict().items(), reference.policy.state_dict().items()):
        assert th.equal(a, b), name


def test_a_client_that_drops_out_for_a_round_does_not_stop_the_server(tmp_path, caplog):
    LOGGER.addHandler(
        caplog.handler
    )  # the server runs in a thread; catch its records wherever they propagate
    try:
        with caplog.at_level(logging.WARNING, logger=LOGGER.name):
            run = run_flower_simulation(SPEC, output_dir=tmp_path, num_rounds=3, drop_out="1:2")
    finally:
        LOGGER.removeHandler(caplog.handler)
    assert run.missing == {2: [1]}
    missing = [r for r in caplog.records if r.name == LOGGER.name and "round 2: node 1" in r.getMessage()]
    assert missing and "is missing" in missing[0].getMessage()
    assert [int(row["n_replies"]) for row in run.metrics] == [3, 2, 3]
    # the missing node keeps its partition; the others were decided over the two replies
    assert run.metrics[1]["partition_node_1"] == run.metrics[0]["partition_node_1"]
    assert run.metrics[1]["total_reward_node_1"] == ""
    model = run.load_model()
    assert model._n_epochs == 3
    assert all(th.isfinite(p).all() for p in model.policy.parameters())
