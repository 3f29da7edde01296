"""Byzantine clients and robust aggregation on the Flower federation, against in-process FedPG(faults=...)."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch as th

os.environ["FLWR_TELEMETRY_ENABLED"] = "0"
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
os.environ.setdefault("RAY_ACCEL_ENV_VAR_OVERRIDE_ON_ZERO", "0")
pytest.importorskip("flwr")

from sb3_fed.callbacks import FedCallback
from sb3_fed.distributed.flower import FlowerSettings, run_config_for, run_flower_simulation
from sb3_fed.distributed.flower.client_app import corrupt_gradient, fault_generator
from sb3_fed.distributed.flower.config import CLIENT_FAULTS, faults_to_run_config
from sb3_fed.experiments.grid import RunSpec
from sb3_fed.experiments.runner import make_run_federation
from sb3_fed.faults import Crash, Fault, RandomNoise, SignFlip, apply_faults
from sb3_fed.fedpg import FedPG

pytestmark = pytest.mark.flower

# the exact-match test's run: 3 nodes, a trace budget the rounds do not reach
SPEC = RunSpec.from_budget("fedpg-ap", "test", seed=3, total_traces=1000)
ROUNDS = 3


class _Epochs(FedCallback):
    """Stops after ``epochs`` epochs and keeps each epoch's total reward."""

    def __init__(self, epochs: int):
        super().__init__()
        self.epochs = epochs
        self.rewards: list[float] = []

    def _on_epoch_end(self, data) -> bool:
        self.rewards.append(data.metrics["rollout/total_reward"])
        return data.epoch < self.epochs

    def _on_step(self) -> bool:
        return True


def _in_process(
    faults: dict, aggregation: str, epochs: int = ROUNDS, node_momentum: float | None = None
) -> tuple[FedPG, _Epochs]:
    """FedPG as build_model makes SPEC's, with node_seeding='per_node', faults and a rule, in this process."""
    model = FedPG(
        "HybridMlpPolicy",
        make_run_federation(SPEC),
        e0=SPEC.e0,
        thresholds=SPEC.thresholds,
        threshold_mode=SPEC.threshold_mode,
        personalization="adaptive",
        local_batch=SPEC.local_batch,
        master_batch=SPEC.master_batch,
        learning_rate=SPEC.learning_rate,
        gamma=SPEC.gamma,
        policy_kwargs=dict(net_arch=list(SPEC.net_arch)),
        seed=SPEC.seed,
        device="cpu",
        node_seeding="per_node",
        faults=faults,
        aggregation=aggregation,
        node_momentum=node_momentum,
    )
    recorder = _Epochs(epochs)
    model.learn(total_traces=SPEC.total_traces, callback=recorder)
    return model, recorder


def _assert_same_run(run, server: FedPG, reference: FedPG, rewards: list[float]) -> None:
    # Same seeds, same code, one torch thread each side: bit for bit, as the fault-free exact-match test
    for (name, a), (_, b) in zip(server.policy.state_dict().items(), reference.policy.state_dict().items()):
        assert th.equal(a, b), name
    np.testing.assert_array_equal(server._partition, reference._partition)
    assert [float(row["total_reward"]) for row in run.metrics] == rewards


class _ClientNoise(Fault):
    """In process, the noise a Flower client of ``node`` draws: RandomNoise with fault_generator(seed, n, c)."""

    def __init__(self, node: int, seed: int):
        self.node, self.seed, self.epoch = node, seed, 0

    def corrupt(self, gradients, honest, generator):
        self.epoch += 1  # called once per epoch, epochs 1, 2, ...
        generator = fault_generator(self.seed, self.node, self.epoch)
        return corrupt_gradient(RandomNoise(), gradients[0], generator)[None]


# --- settings and the client's corruption ---------------------------------------------------------


def test_settings_parse_faults_and_aggregation():
    settings = FlowerSettings.from_run_config(
        {"faults": " 2:random_noise, 0:sign_flip", "aggregation": "mean"}
    )
    assert dict(settings.faults) == {0: "sign_flip", 2: "random_noise"}
    trimmed = FlowerSettings.from_run_config(
        {"aggregation": "trimmed_mean", "aggregation-kwargs": '{"trim": 1}'}
    )
    assert trimmed.aggregation == "trimmed_mean" and trimmed.make_aggregation().trim == 1
    guard = FlowerSettings.from_run_config(
        {"aggregation": "sign_guard", "aggregation-kwargs": '{"radius": 0.1}'}
    )
    assert type(guard.make_aggregation()).__name__ == "SignGuard" and guard.make_aggregation().radius == 0.1
    assert faults_to_run_config(settings.faults) == "0:sign_flip,2:random_noise"
    # the default: the paper's mean, no faults; run_config_for passes both keys
    plain = FlowerSettings.from_run_config(run_config_for(SPEC))
    assert plain.aggregation == "mean" and dict(plain.faults) == {}
    config = run_config_for(SPEC, aggregation="fedpg_br", faults="1:crash")
    assert FlowerSettings.from_run_config(config).aggregation == "fedpg_br"
    # a client's fault: from the run config or its node config's byzantine flag
    assert isinstance(settings.client_fault(0), SignFlip)
    assert settings.client_fault(1) is None
    assert isinstance(settings.client_fault(1, "crash"), Crash)
    assert isinstance(settings.client_fault(0, "sign_flip"), SignFlip)


@pytest.mark.parametrize(
    ("config", "match"),
    [
        ({"aggregation": "average"}, r"aggregation must be one of \('mean', 'median'"),
        ({"aggregation": "median", "aggregation-kwargs": '{"trim": 1}'}, "bad parameters"),
        (
            {"faults": "1:fedpg_attack"},
            r"faults \(partition 1\): fault 'fedpg_attack' cannot run on a Flower client",
        ),
        ({"faults": "0:little_is_enough"}, "'little_is_enough' cannot run on a Flower client"),
        ({"faults": "1:bit_flip"}, r"must be one of \('random_noise', .*'bit_flip' is not a fault"),
        ({"faults": "3:sign_flip"}, r"fault node must be an integer in \[0, 2\], got 3"),
        ({"faults": "1-sign_flip"}, "faults must look like 'PARTITION:FAULT"),
        ({"faults": "1:sign_flip,1:crash"}, "names partition 1 twice"),
        # 2 of 3 Byzantine: the median tolerates 1 (f < N / 2), as FedPG(faults=...) refuses
        ({"faults": "0:sign_flip,1:random_noise", "aggregation": "median"}, "tolerates at most 1"),
    ],
)
def test_bad_faults_and_rules_raise_clear_errors(config, match):
    with pytest.raises(ValueError, match=match):
        FlowerSettings.from_run_config(config)


def test_a_node_config_flag_is_checked_against_the_run_config():
    settings = FlowerSettings.from_run_config({"faults": "0:sign_flip"})
    with pytest.raises(ValueError, match="'sign_flip' in the run config's faults but 'random_noise'"):
        settings.client_fault(0, "random_noise")
    with pytest.raises(ValueError, match=r"node config byzantine \(partition 2\): fault 'little_is_enough'"):
        settings.client_fault(2, "little_is_enough")
    assert set(CLIENT_FAULTS) == {"random_noise", "random_action", "sign_flip", "crash"}


def test_client_corruption_is_the_fault_models_and_repeats():
    gradient = th.linspace(-1.0, 2.0, 11)
    # sign flip: -2.5 mu_n, exactly
    assert th.equal(corrupt_gradient(SignFlip(), gradient, fault_generator(3, 1, 1)), -2.5 * gradient)
    # random noise: mu_n + U(-1, 1) * 3 * (max - min) per coordinate, so within 9 of mu_n here
    noisy = corrupt_gradient(RandomNoise(), gradient, fault_generator(3, 1, 1))
    assert noisy.shape == gradient.shape and noisy.dtype == gradient.dtype
    deviation = (noisy - gradient).abs()
    assert float(deviation.max()) <= 9.0 and float(deviation.min()) > 0.0
    # the same (seed, partition, round) repeats it; another partition, round or seed draws anew
    again = corrupt_gradient(RandomNoise(), gradient, fault_generator(3, 1, 1))
    assert th.equal(noisy, again)
    for other in ((3, 2, 1), (3, 1, 2), (4, 1, 1)):
        assert not th.equal(noisy, corrupt_gradient(RandomNoise(), gradient, fault_generator(*other)))
    # a lone client's message is apply_faults' for one faulty node with no honest ones
    sent = apply_faults(gradient[None], {0: RandomNoise()}, fault_generator(3, 1, 1))
    assert sent.nodes == [0] and th.equal(sent.gradients[0], noisy)
    assert corrupt_gradient(Crash(), gradient, fault_generator(3, 1, 1)) is None


# --- run_simulation against in-process FedPG --------------------------------------------------


def test_a_sign_flipping_client_under_the_median_matches_in_process_fedpg(tmp_path):
    run = run_flower_simulation(
        SPEC, output_dir=tmp_path, num_rounds=ROUNDS, aggregation="median", faults={1: "sign_flip"}
    )
    assert run.missing == {}
    assert run.summary["aggregation"] == {"name": "median", "kwargs": {}}
    assert run.summary["faults"] == {"1": "sign_flip"}
    server = run.load_model()
    assert type(server.aggregation_strategy).__name__ == "CoordinateMedian"
    reference, epochs = _in_process({1: "sign_flip"}, "median")
    _assert_same_run(run, server, reference, epochs.rewards)
    assert (server.num_traces, server.num_timesteps) == (reference.num_traces, reference.num_timesteps)
    # and the attack changed the run: the fault-free median run differs
    honest, _ = _in_process({}, "median")
    assert not all(
        th.equal(a, b)
        for a, b in zip(server.policy.state_dict().values(), honest.policy.state_dict().values())
    )


def test_a_sign_flipping_client_with_node_momentum_matches_in_process_fedpg(tmp_path):
    spec = SPEC.replace(node_momentum=0.9)
    run = run_flower_simulation(
        spec, output_dir=tmp_path, num_rounds=ROUNDS, aggregation="centered_clip", faults={1: "sign_flip"}
    )
    assert run.missing == {}
    server = run.load_model()
    reference, epochs = _in_process({1: "sign_flip"}, "centered_clip", node_momentum=0.9)
    _assert_same_run(run, server, reference, epochs.rewards)
    # and the momentum changed the run
    plain, _ = _in_process({1: "sign_flip"}, "centered_clip")
    assert not all(
        th.equal(a, b)
        for a, b in zip(server.policy.state_dict().values(), plain.policy.state_dict().values())
    )


@pytest.mark.slow
def test_random_noise_random_action_and_crash_clients_match_in_process_fedpg(tmp_path):
    faults = {0: "random_noise", 1: "random_action", 2: "crash"}
    run = run_flower_simulation(SPEC, output_dir=tmp_path, num_rounds=ROUNDS, faults=faults)
    # the crashed client never replies: left out of every round, its partition kept
    assert run.missing == {c: [2] for c in range(1, ROUNDS + 1)}
    assert [int(row["n_replies"]) for row in run.metrics] == [2] * ROUNDS
    server = run.load_model()
    # in process: node 0 draws the client's noise (seeded by (seed, 0, c)); the other two as named
    reference, epochs = _in_process({0: _ClientNoise(0, SPEC.seed), 1: "random_action", 2: "crash"}, "mean")
    _assert_same_run(run, server, reference, epochs.rewards)
    # the server counts the traces it received; in process the crashed node's are counted too
    assert server.num_traces < reference.num_traces
