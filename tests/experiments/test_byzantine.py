"""The ``byzantine`` experiment: RunSpec's aggregation / faults / env fields, the grid, the greedy
evaluation, and its figures from stored results (test budget, a few of its runs)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from sb3_fed import FedCallback
from sb3_fed.aggregation import AGGREGATIONS
from sb3_fed.experiments.figures import (
    byzantine_cartpole_summary,
    byzantine_sagin_summary,
    curve_mean_std,
    fig_byzantine_cartpole,
    honest_reward,
    per_node_traces,
    plot_figure,
)
from sb3_fed.experiments.grid import (
    AGGREGATION_NAMES,
    BUDGETS,
    CARTPOLE,
    EXPERIMENTS,
    FAULT_NAMES,
    RunSpec,
)
from sb3_fed.experiments.models import build_model
from sb3_fed.experiments.results import check_manifest, experiment_dir, load_runs
from sb3_fed.experiments.runner import run_specs
from sb3_fed.experiments.training import run_one
from sb3_fed.faults import FAULTS

#: the runs the figure tests train (test budget, seed 0): CartPole and SAGIN, with and without attack
SUBSET = (
    "cartpole-none-fedpg_br",
    "cartpole-sign_flip-mean",
    "cartpole-sign_flip-fedpg_br",
    "sagin-none-mean",
    "sagin-sign_flip-median",
    "sagin-crash-mean",
)


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def test_the_names_are_the_registries():
    assert AGGREGATION_NAMES == AGGREGATIONS
    assert set(FAULT_NAMES) == set(FAULTS)


def test_new_fields_at_their_defaults_keep_the_hash():
    spec = RunSpec.from_budget("fedpg-ap", "quick")
    same = spec.replace(env_id="sagin", aggregation="mean", faults=(), node_momentum=0, greedy_eval_every=0)
    assert same.config_hash() == spec.config_hash()
    assert not {"env_id", "aggregation", "faults", "node_momentum", "greedy_eval_every"} & set(
        spec.fingerprint()
    )
    assert spec.replace(aggregation="median").config_hash() != spec.config_hash()
    assert spec.replace(faults=((0, "sign_flip"),)).config_hash() != spec.config_hash()
    assert spec.replace(node_momentum=0.9).config_hash() != spec.config_hash()


def test_faults_are_normalised_and_round_trip():
    spec = RunSpec.from_budget("fedpg-np", "test", faults={2: "crash", 0: "sign_flip"}, aggregation="median")
    assert spec.faults == ((0, "sign_flip"), (2, "crash")) and spec.n_byzantine == 2
    assert RunSpec.from_dict(json.loads(json.dumps(spec.to_dict()))) == spec


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"aggregation": "krumm"}, "unknown aggregation 'krumm'; valid rules: mean, median"),
        ({"faults": {0: "flip"}}, "unknown faults name 'flip'; valid faults: random_noise"),
        ({"faults": {3: "sign_flip"}}, r"faults node must be an integer in \[0, 2\], got 3"),
        ({"faults": [(0, "sign_flip"), (0, "crash")]}, r"each node can carry one fault, got nodes \[0, 0\]"),
        ({"faults": [(0,)]}, "each entry must be a"),
        ({"env_id": "Pendulum-v1"}, "unknown env_id 'Pendulum-v1'; valid envs: sagin, CartPole-v1"),
        ({"env_id": CARTPOLE}, "leave them empty with env_id='CartPole-v1'"),
        ({"greedy_eval_every": 2}, "greedy_eval_every applies to env_id='CartPole-v1' only"),
        ({"method": "svrpg", "aggregation": "median"}, "aggregation apply to the native FedPG methods"),
        ({"method": "svrpg", "node_momentum": 0.5}, "node_momentum apply to the native FedPG methods"),
        ({"node_momentum": 1.0}, r"node_momentum must be a number in \[0, 1\), got 1.0"),
        ({"node_momentum": "0.9"}, r"node_momentum must be a number in \[0, 1\)"),
        ({"greedy_eval_episodes": 0}, r"greedy_eval_episodes must be"),
    ],
)
def test_bad_byzantine_settings_are_refused(changes, match):
    changes = dict(changes)
    with pytest.raises(ValueError, match=match):
        RunSpec.from_budget(changes.pop("method", "fedpg-ap"), "test", **changes)


def test_the_grid_is_fedpg_br_setting_and_the_sagin_one():
    experiment = EXPERIMENTS["byzantine"]
    assert len(experiment.groups) == 5 * 8 + 5 * (8 + 1) + 1
    specs = {s.run_id: s for s in experiment.runs("paper")}
    silent = specs["sagin-crash-mean_seed3"]
    assert silent.faults == ((0, "crash"),) and silent.aggregation == "mean" and silent.node_momentum == 0.0
    cart = specs["cartpole-sign_flip-fedpg_br_seed0"]
    assert cart.env_id == CARTPOLE and cart.n_hotspots == 10 and cart.net_arch == (16, 16)
    assert cart.local_batch == (12, 20) and cart.master_batch == 4 and cart.gamma == 0.999
    assert cart.learning_rate == 1e-3 and cart.total_traces == 1000 * 11 and cart.method == "fedpg-np"
    assert cart.faults == ((0, "sign_flip"), (1, "sign_flip"), (2, "sign_flip"))
    assert sum(s.env_id == CARTPOLE for s in specs.values()) == 40 * BUDGETS["paper"].cartpole_seeds
    assert specs["sagin-sign_flip-centered_clip_seed4"].aggregation == "centered_clip"
    assert specs["sagin-little_is_enough-bucketing_seed4"].aggregation == "bucketing"
    assert specs["sagin-little_is_enough-sign_guard_seed0"].aggregation == "sign_guard"
    momentum = specs["sagin-sign_flip-momentum_centered_clip_seed2"]
    assert momentum.aggregation == "centered_clip" and momentum.node_momentum == 0.9
    assert momentum.label == "centered_clip, node momentum 0.9 (sign_flip)"
    assert specs["sagin-sign_flip-centered_clip_seed2"].node_momentum == 0.0
    assert not any(s.node_momentum for s in specs.values() if s.env_id == CARTPOLE)
    sagin = specs["sagin-little_is_enough-multi_krum_seed4"]
    assert sagin.n_hotspots == 5 and sagin.faults == ((0, "little_is_enough"),) and sagin.method == "fedpg-ap"
    assert sagin.faulty_nodes == (0,) and cart.faulty_nodes == (0, 1, 2)
    assert sagin.net_arch == BUDGETS["paper"].net_arch and sagin.greedy_eval_every == 0
    assert not specs["sagin-none-mean_seed0"].faults and specs["sagin-none-mean_seed0"].aggregation == "mean"
    # the manifest names what the groups set, and only the byzantine groups carry the new keys
    manifest = experiment.manifest("quick")
    entry = next(g for g in manifest["groups"] if g["group"] == "cartpole-sign_flip-fedpg_br")
    assert entry["faults"] == [[0, "sign_flip"], [1, "sign_flip"], [2, "sign_flip"]]
    assert entry["total_traces"] == 200 * 11 and entry["env_id"] == CARTPOLE
    assert "faults" not in EXPERIMENTS["training_comparison"].manifest("quick")["groups"][0]
    entry = next(g for g in manifest["groups"] if g["group"] == "sagin-none-momentum_centered_clip")
    assert entry["node_momentum"] == 0.9 and entry["aggregation"] == "centered_clip" and "faults" not in entry
    assert not any("node_momentum" in g for g in manifest["groups"] if "momentum" not in g["group"])


def test_random_action_nodes_act_at_random():
    """The random-action node's own reward differs from the honest run's, the others' do not (epoch 1)."""
    spec = RunSpec.from_budget("fedpg-np", "test", env_id=CARTPOLE, env_kwargs={}, n_hotspots=3, e0=0)
    honest = build_model(spec)
    faulty = build_model(spec.replace(faults=((0, "random_action"),), aggregation="median"))
    rewards = []
    for model in (honest, faulty):
        seen = _FirstEpoch()
        model.learn(total_traces=20, callback=seen)
        rewards.append(seen.rewards)
    assert rewards[0][0] != rewards[1][0]  # node 0 acts at random
    assert rewards[0][1:] == rewards[1][1:]  # the same traces for the others in epoch 1


def test_build_model_gives_the_nodes_momentum_only_when_set():
    spec = RunSpec.from_budget("fedpg-ap", "test", aggregation="centered_clip", faults={0: "sign_flip"})
    assert build_model(spec).node_momentum_strategy is None
    model = build_model(spec.replace(node_momentum=0.9))
    assert (
        model.node_momentum_strategy.beta == 0.9 and model.node_momentum_strategy.n_nodes == spec.n_hotspots
    )


class _FirstEpoch(FedCallback):
    def __init__(self) -> None:
        super().__init__()
        self.rewards: list[float] = []

    def _on_epoch_end(self, data) -> bool:
        if not self.rewards:
            self.rewards = [float(data.metrics[f"rollout/total_reward_node_{n}"]) for n in range(3)]
        return True


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("results")
    experiment = EXPERIMENTS["byzantine"]
    exp_dir = experiment_dir(out, "byzantine")
    exp_dir.mkdir(parents=True)
    check_manifest(exp_dir, experiment.manifest("test"))
    specs = [s for s in experiment.runs("test", seeds=[0]) if s.group in SUBSET]
    run_specs(specs, exp_dir, progress=False)
    return out


def test_greedy_return_is_recorded_every_k_epochs_and_at_the_end(results):
    run_dir = results / "byzantine" / "cartpole-none-fedpg_br_seed0"
    rows = _rows(run_dir / "metrics.csv")
    every = BUDGETS["test"].cartpole_eval_every
    scored = [int(r["epoch"]) for r in rows if r["greedy_return"]]
    assert scored == [int(r["epoch"]) for r in rows if int(r["epoch"]) % every == 0 or r is rows[-1]]
    values = [float(r["greedy_return"]) for r in rows if r["greedy_return"]]
    assert all(8.0 <= v <= 500.0 for v in values)  # CartPole: at least 8 steps, at most 500
    done = json.loads((run_dir / "DONE").read_text())
    assert done["final_greedy_return"] == pytest.approx(values[-1], rel=0, abs=0)
    assert "greedy_return" not in _rows(results / "byzantine" / "sagin-none-mean_seed0" / "metrics.csv")[0]


def test_the_greedy_evaluation_does_not_change_the_training(results, tmp_path):
    spec = load_runs(results, "byzantine")["cartpole-none-fedpg_br"][0].spec
    run_one(spec.replace(greedy_eval_every=0), tmp_path / "plain")
    plain = _rows(tmp_path / "plain" / "metrics.csv")
    scored = _rows(results / "byzantine" / "cartpole-none-fedpg_br_seed0" / "metrics.csv")
    for column in ("traces", "timesteps", "total_reward", "local_loss", "master_loss", "grad_norm_mean"):
        assert [r[column] for r in plain] == [r[column] for r in scored]


def test_the_cartpole_figure_is_the_stored_greedy_returns(results):
    fig = fig_byzantine_cartpole(results)
    assert [ax.get_title() for ax in fig.axes] == ["no attack", "sign_flip, 3 of 10"]
    runs = load_runs(results, "byzantine")["cartpole-sign_flip-fedpg_br"]
    line = next(
        line
        for ax in fig.axes
        for line in ax.get_lines()
        if line.get_gid() == "mean:cartpole-sign_flip-fedpg_br"
    )
    grid, mean, _ = curve_mean_std([per_node_traces(r) for r in runs], "greedy_return")
    np.testing.assert_allclose(line.get_xdata(), grid, rtol=1e-12)
    np.testing.assert_allclose(line.get_ydata(), mean, rtol=1e-12)
    # x in traces per node: all traces / (N + 1), as FedPG-BR counts them
    last = float(_rows(runs[0].run_dir / "metrics.csv")[-1]["traces"])
    assert per_node_traces(runs[0]).metrics["traces"][-1] == pytest.approx(last / 11, rel=1e-12)
    rows = {(r["attack"], r["rule"]): r for r in byzantine_cartpole_summary(results)}
    assert (
        rows[("sign_flip", "fedpg_br")]["runs"] == 1
        and 8.0 <= rows[("none", "fedpg_br")]["final_greedy"] <= 500.0
    )


def test_the_sagin_figure_and_summary(results):
    fig = plot_figure("byzantine_sagin", results)
    assert [ax.get_title() for ax in fig.axes] == ["sign_flip, 1 of 5"]
    rows = {(r["attack"], r["rule"]): r for r in byzantine_sagin_summary(results)}
    assert rows[("none", "mean")]["share_of_attack_free"] == pytest.approx(1.0, rel=1e-12)
    # the honest nodes' reward: node 0 (faulty) is left out of the sign-flip runs' mean
    run = load_runs(results, "byzantine")["sagin-sign_flip-median"][0]
    rows_csv = _rows(run.run_dir / "metrics.csv")
    expected = np.mean([[float(r[f"total_reward_node_{n}"]) for n in range(1, 5)] for r in rows_csv], axis=1)
    np.testing.assert_allclose(honest_reward(run).metrics["honest_reward"], expected, rtol=1e-12)
    # the dashed reference is the attack-free mean rule on the panel's honest nodes (node 0 left out)
    dashed = next(line for line in fig.axes[0].get_lines() if line.get_label() == "mean, no attack")
    free_runs = load_runs(results, "byzantine")["sagin-none-mean"]
    _, free_mean, _ = curve_mean_std([honest_reward(r, faulty={0}) for r in free_runs], "honest_reward")
    np.testing.assert_allclose(dashed.get_ydata(), free_mean, rtol=1e-12)
    # the silent node's run is no panel of its own but a dotted reference in each (honest nodes 1-4)
    dotted = next(line for line in fig.axes[0].get_lines() if line.get_label() == "mean, node 0 silent")
    silent_runs = load_runs(results, "byzantine")["sagin-crash-mean"]
    _, silent_mean, _ = curve_mean_std([honest_reward(r) for r in silent_runs], "honest_reward")
    np.testing.assert_allclose(dotted.get_ydata(), silent_mean, rtol=1e-12)
    assert not np.allclose(silent_mean, free_mean[: len(silent_mean)])
    # the share compares like for like: the attack-free mean runs scored on the same honest nodes
    window = json.loads((results / "byzantine" / "experiment.json").read_text())["final_traces"]
    free = load_runs(results, "byzantine")["sagin-none-mean"][0]
    free_rows = _rows(free.run_dir / "metrics.csv")
    free_honest = np.mean(
        [[float(r[f"total_reward_node_{n}"]) for n in range(1, 5)] for r in free_rows], axis=1
    )
    np.testing.assert_allclose(
        honest_reward(free, faulty={0}).metrics["honest_reward"], free_honest, rtol=1e-12
    )
    attacked = rows[("sign_flip", "median")]
    traces = np.array([float(r["traces"]) for r in rows_csv])
    free_traces = np.array([float(r["traces"]) for r in free_rows])
    expected_final = expected[traces >= traces[-1] - window].mean()
    expected_base = free_honest[free_traces >= free_traces[-1] - window].mean()
    assert attacked["final_reward"] == pytest.approx(expected_final, rel=1e-9)
    assert attacked["share_of_attack_free"] == pytest.approx(expected_final / expected_base, rel=1e-9)
