"""The experiment runner: results layout, exact resume after a crash, skip finished runs, refuse other configs."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch as th

from sb3_fed.experiments import grid, runner
from sb3_fed.experiments.grid import EXPERIMENTS, RunSpec
from sb3_fed.experiments.runner import (
    FAULT_ENV,
    WALL_CLOCK_COLUMNS,
    InjectedFault,
    ResultsMismatchError,
    RunFailedError,
    load_model,
    read_metrics,
    run_experiment,
    run_one,
    run_specs,
)

ROOT = Path(__file__).resolve().parents[2]


def _spec(**changes) -> RunSpec:
    # test budget, 7-8 epochs, a checkpoint every 2 epochs
    method = changes.pop("method", "fedpg-ap")
    values = dict(total_traces=140, checkpoint_every=2, experiment="test_runner")
    values.update(changes)
    return RunSpec.from_budget(method, "test", **values)


def _rows(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / "metrics.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    return [{k: v for k, v in row.items() if k not in WALL_CLOCK_COLUMNS} for row in rows]


def _parameters(run_dir: Path) -> list[th.Tensor]:
    model, _ = load_model(run_dir)
    return [p.detach().clone() for node in model.node_policies for p in node.parameters()] + [
        p.detach().clone() for p in model.policy.parameters()
    ]


@pytest.fixture(scope="module")
def straight(tmp_path_factory) -> dict[str, Path]:
    """Uninterrupted runs of FedPG-AP and SVRPG (the reference for the resume tests)."""
    root = tmp_path_factory.mktemp("straight")
    dirs = {}
    methods = ["fedpg-ap", "svrpg", "ppo-local"]
    for method in methods:
        result = run_one(_spec(method=method), root / method)
        assert result.status == "trained"
        dirs[method] = root / method
    return dirs


def test_results_layout(straight):
    run_dir = straight["fedpg-ap"]
    assert sorted(p.name for p in run_dir.iterdir()) == ["DONE", "config.json", "metrics.csv", "model.zip"]
    config = json.loads((run_dir / "config.json").read_text())
    spec = _spec()
    assert config["config_hash"] == spec.config_hash() and config["config_version"] == grid.CONFIG_VERSION
    assert RunSpec.from_dict(config["spec"]) == spec
    metrics = read_metrics(run_dir)
    n_epochs = len(metrics["epoch"])
    assert n_epochs >= 5 and np.array_equal(metrics["epoch"], np.arange(1, n_epochs + 1))
    assert metrics["traces"][-1] >= 140 and np.all(np.diff(metrics["traces"]) > 0)
    for column in (
        "timesteps",
        "total_reward",
        "total_reward_node_2",
        "local_loss",
        "master_loss",
        "grad_distance_mean",
        "distance_to_median_node_0",
        "partition_node_1",
        "inner_loop_length",
        "iw_max",
        "iw_ess",
        "wall_time_s",
    ):
        assert column in metrics, column
    assert np.allclose(
        metrics["total_reward"], np.mean([metrics[f"total_reward_node_{n}"] for n in range(3)], axis=0)
    )
    done = json.loads((run_dir / "DONE").read_text())
    assert done["epochs"] == n_epochs and done["traces"] == metrics["traces"][-1]


@pytest.mark.parametrize("method", ["fedpg-ap", "svrpg", "ppo-local"])
def test_a_crashed_run_resumes_to_the_same_final_metrics(tmp_path, monkeypatch, straight, method):
    run_dir = tmp_path / "run"
    monkeypatch.setenv(
        FAULT_ENV, "3"
    )  # crash after epoch 3: its metrics are written, the checkpoint is epoch 2's
    with pytest.raises(InjectedFault, match="after epoch 3"):
        run_one(_spec(method=method), run_dir)
    assert len(_rows(run_dir)) == 3 and (run_dir / "checkpoint.zip").exists()
    assert not (run_dir / "DONE").exists() and not (run_dir / "model.zip").exists()
    monkeypatch.delenv(FAULT_ENV)
    result = run_one(_spec(method=method), run_dir)  # the same call again
    assert result.status == "resumed"
    assert _rows(run_dir) == _rows(straight[method])  # exact, every column but the wall clock
    if method != "ppo-local":
        assert all(th.equal(a, b) for a, b in zip(_parameters(run_dir), _parameters(straight[method])))
    assert not (run_dir / "checkpoint.zip").exists() and (run_dir / "DONE").exists()


def test_a_failed_run_is_reported_when_it_fails(tmp_path, monkeypatch, capsys):
    """A grid of hours must not hide a failure until its end: stderr names the run at once."""
    specs = [_spec(method="fedpg-ap", total_traces=60, experiment="fail", seed=s) for s in (0, 1)]

    def diverge(spec, run_dir, progress=True):
        raise FloatingPointError(f"{spec.run_id} diverged")

    monkeypatch.setattr(runner, "run_one", diverge)
    reported = []
    with pytest.raises(RunFailedError, match="2 of 2 runs failed"):
        run_specs(specs, tmp_path / "fail", workers=1, progress=False, on_result=lambda r: reported.append(r))
    err = capsys.readouterr().err
    assert "fail/fedpg-ap_seed0 failed (FloatingPointError: fedpg-ap_seed0 diverged)" in err
    assert "the other runs go on" in err
    assert err.index("fedpg-ap_seed0 failed") < err.index("fedpg-ap_seed1 failed")
    assert [r.status for r in reported] == ["failed", "failed"]


def test_loading_a_missing_model_names_the_command_that_makes_it(straight, tmp_path):
    bare = tmp_path / "fedpg-ap_seed0"
    bare.mkdir()
    shutil.copy(straight["fedpg-ap"] / "config.json", bare / "config.json")
    with pytest.raises(FileNotFoundError, match=r"model\.zip does not exist: models are not stored"):
        runner.load_model(bare)
    spec = _spec(experiment="training_comparison")
    assert "sagin-fed run training_comparison --budget test --out NEW_DIR" in runner.missing_model_hint(spec)


def test_a_finished_run_is_not_recomputed(straight, monkeypatch):
    run_dir = straight["fedpg-ap"]
    before = {p.name: p.stat().st_mtime_ns for p in run_dir.iterdir()}

    def fail(*args, **kwargs):
        raise AssertionError("a finished run must not be rebuilt")

    monkeypatch.setattr(runner, "build_model", fail)
    monkeypatch.setattr(runner, "make_run_federation", fail)
    result = run_one(_spec(), run_dir)
    assert result.status == "skipped" and result.epochs == len(_rows(run_dir))
    assert {p.name: p.stat().st_mtime_ns for p in run_dir.iterdir()} == before


@pytest.mark.slow  # two fresh Python processes (imports of torch and SB3 dominate)
def test_killed_process_resumes_exactly(tmp_path, straight):
    """SIGKILL in the middle of `sagin-fed train` (no clean-up at all), then the same command again."""
    spec = _spec()
    args = [sys.executable, "-m", "sb3_fed.cli", "train", "--config", str(tmp_path / "spec.json")]
    args += ["--out", str(tmp_path), "--no-progress"]
    (tmp_path / "spec.json").write_text(json.dumps({**spec.to_dict(), "experiment": "killed"}))
    env = {**os.environ, FAULT_ENV: "5:kill", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    killed = subprocess.run(args, env=env, capture_output=True, text=True, timeout=300)
    assert killed.returncode == -9, killed.stderr
    run_dir = tmp_path / "killed" / spec.run_id
    assert len(_rows(run_dir)) == 5 and (run_dir / "checkpoint.zip").exists()
    del env[FAULT_ENV]
    resumed = subprocess.run(args, env=env, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert resumed.stdout.splitlines()[-1].startswith("resumed:")
    assert _rows(run_dir) == _rows(straight["fedpg-ap"])


def test_another_config_is_refused_not_mixed_in(tmp_path, straight):
    run_dir = tmp_path / "run"
    run_one(_spec(total_traces=40), run_dir)
    with pytest.raises(ResultsMismatchError, match="differing settings: seed, total_traces"):
        run_one(_spec(seed=5), run_dir)
    config = json.loads((run_dir / "config.json").read_text())
    config["config_version"] = grid.CONFIG_VERSION - 1
    (run_dir / "config.json").write_text(json.dumps(config))
    with pytest.raises(ResultsMismatchError, match="config version 0, this is version 1"):
        run_one(_spec(total_traces=40), run_dir)


def test_an_experiment_folder_of_another_budget_is_refused(tmp_path, monkeypatch):
    exp_dir = tmp_path / "training_comparison"
    exp_dir.mkdir()
    manifest = EXPERIMENTS["training_comparison"].manifest("quick")
    (exp_dir / "experiment.json").write_text(json.dumps(manifest))
    monkeypatch.setattr(runner, "run_specs", lambda *a, **k: pytest.fail("must refuse before running"))
    with pytest.raises(ResultsMismatchError, match="budget='quick', this run has budget='test'"):
        run_experiment("training_comparison", "test", out=tmp_path, progress=False)


@pytest.mark.slow  # two process pools of spawned workers
def test_parallel_workers_give_the_same_results_and_report_failures(tmp_path, monkeypatch):
    specs = [_spec(method=m, total_traces=60, experiment="par") for m in ("fedpg-ap", "fedpg-np", "svrpg")]
    inline = run_specs(specs, tmp_path / "inline", workers=1, progress=False)
    assert [r.status for r in inline] == ["trained"] * 3
    monkeypatch.setenv(FAULT_ENV, "2")  # every worker's run crashes after epoch 2
    with pytest.raises(RunFailedError, match=r"3 of 3 runs failed .*rerun the same command to resume"):
        run_specs(specs, tmp_path / "pool", workers=2, progress=False)
    monkeypatch.delenv(FAULT_ENV)
    pooled = run_specs(specs, tmp_path / "pool", workers=2, progress=False)
    assert [r.status for r in pooled] == ["resumed"] * 3
    for spec in specs:
        assert _rows(tmp_path / "pool" / spec.run_id) == _rows(tmp_path / "inline" / spec.run_id)
    again = run_specs(specs, tmp_path / "pool", workers=1, progress=False)
    assert [r.status for r in again] == ["skipped"] * 3


def test_validation_uses_the_median_run_and_the_reference_bounds(tmp_path):
    from sb3_fed.experiments.validation import median_and_worst, run_seed_validation, run_validation

    run_experiment("validation", "test", seeds=3, out=tmp_path, progress=False)
    out = tmp_path / "validation"
    with open(out / "summary.csv", newline="") as handle:
        summary = list(csv.DictReader(handle))
    everything = [r for r in summary if r["node"] == "all"]
    assert [r["policy"] for r in everything] == [
        "fedpg-ap",
        "fedpg-np",
        "fedpg-fp",
        "svrpg",
        "random",
        "aligned-hover",
        "csi-oracle",
    ]
    assert all(int(r["n_runs"]) == 3 * grid.BUDGETS["test"].eval_runs for r in everything)  # 3 nodes
    by_group = runner.load_runs(tmp_path, "training_comparison")
    for row in (r for r in everything if r["kind"] == "method"):
        median, worst = median_and_worst(by_group[row["policy"]], grid.BUDGETS["test"].final_traces)
        finals = sorted(
            runner.final_window_mean(r.metrics, "total_reward", grid.BUDGETS["test"].final_traces)
            for r in by_group[row["policy"]]
        )
        assert row["source_run"] == median.run_id
        assert (
            runner.final_window_mean(median.metrics, "total_reward", grid.BUDGETS["test"].final_traces)
            == finals[1]
        )
        assert (
            runner.final_window_mean(worst.metrics, "total_reward", grid.BUDGETS["test"].final_traces)
            == finals[0]
        )
    with open(out / "rates.csv", newline="") as handle:
        rates = list(csv.DictReader(handle))
    assert len(rates) == 7 * 3 * grid.BUDGETS["test"].eval_runs
    mtime = (out / "summary.csv").stat().st_mtime_ns
    run_validation(tmp_path, "test", progress=False)  # unchanged inputs: skipped
    assert (out / "summary.csv").stat().st_mtime_ns == mtime

    # every seed, deterministic and sampled, then the intervals over seeds
    with open(out / "seeds.csv", newline="") as handle:
        seeds = list(csv.DictReader(handle))
    assert len(seeds) == 4 * 3 * 2 * (3 + 1)  # 4 methods x 3 seeds x 2 modes x (3 nodes + all)
    for row in (r for r in everything if r["kind"] == "method"):  # the median run's row is the same number
        same = [
            s
            for s in seeds
            if s["run_id"] == row["source_run"] and s["node"] == "all" and s["mode"] == "deterministic"
        ]
        assert float(same[0]["mean_rate_kbps"]) == pytest.approx(float(row["mean_rate_kbps"]), rel=1e-12)
    with open(out / "intervals.csv", newline="") as handle:
        intervals = list(csv.DictReader(handle))
    for mode in ("deterministic", "sampled"):
        methods = [r for r in intervals if r["kind"] == "method" and r["mode"] == mode]
        assert [r["group"] for r in methods] == ["fedpg-ap", "fedpg-np", "fedpg-fp", "svrpg"]
        for row in methods:
            rates = [
                float(s["mean_rate_kbps"])
                for s in seeds
                if s["group"] == row["group"] and s["node"] == "all" and s["mode"] == mode
            ]
            assert float(row["estimate"]) == pytest.approx(np.mean(rates), rel=1e-12)
            # a resample of one seed three times averages to that seed's rate, up to rounding (1e-12)
            slack = 1e-12 * max(rates)
            low, high = float(row["low"]), float(row["high"])
            assert min(rates) - slack <= low <= float(row["estimate"]) <= high <= max(rates) + slack
        differences = [r for r in intervals if r["kind"] == "difference" and r["mode"] == mode]
        assert len(differences) == 6 and {r["decision"] for r in differences} <= {">", "<", "undecided"}
    mtime = (out / "seeds.csv").stat().st_mtime_ns
    run_seed_validation(tmp_path, "test", progress=False)  # unchanged inputs: skipped
    assert (out / "seeds.csv").stat().st_mtime_ns == mtime
    first = (out / "seeds.csv").read_text()
    (out / "seeds.json").unlink()
    run_seed_validation(tmp_path, "test", progress=False)  # recomputed: the sampled draws repeat
    assert (out / "seeds.csv").read_text() == first
    (tmp_path / "training_comparison" / "svrpg_seed0" / "model.zip").unlink()
    (out / "seeds.json").unlink()
    assert run_seed_validation(tmp_path, "test", progress=False) is None  # a model is missing: skipped


def test_system_model_statistics(tmp_path):
    run_experiment("system_model", "test", out=tmp_path, progress=False)
    out = tmp_path / "system_model"
    names = {p.name for p in out.iterdir()}
    assert {
        "orbit.csv",
        "fas_correlation.csv",
        "rate_cdf.csv",
        "rate_summary.csv",
        "users.csv",
        "DONE",
    } <= names
    with open(out / "rate_summary.csv", newline="") as handle:
        summary = {(r["link_budget"], r["user"]): float(r["mean_rate_kbps"]) for r in csv.DictReader(handle)}
    # the paper preset's LR distance in km is +60 dB (docs/design.md, sec. 3.2): far higher rates than 'physical'
    assert summary[("paper", "fas")] > 1e3 * summary[("physical", "fas")]
    with open(out / "fas_correlation.csv", newline="") as handle:
        correlation = np.array([[float(v) for v in row] for row in list(csv.reader(handle))[1:]])
    assert correlation.shape == (25, 25) and np.allclose(np.diag(correlation), 1.0)


def test_a_run_shared_by_two_experiments_is_trained_once(tmp_path, monkeypatch):
    # FedPG-AP with (2.5, 3.0) and e0 = 1 is initial_partition's e0-1 group and training_comparison's fedpg-ap
    first = run_experiment("initial_partition", "test", seeds=[0], out=tmp_path, progress=False)
    assert [r.status for r in first] == ["trained"] * 3
    source = tmp_path / "initial_partition" / "e0-1_seed0"

    trained = []
    original = runner.run_one

    def record(spec, run_dir, **kwargs):
        trained.append(spec.run_id)
        return original(spec, run_dir, **kwargs)

    monkeypatch.setattr(runner, "run_one", record)
    second = run_experiment("training_comparison", "test", seeds=[0], out=tmp_path, progress=False)
    assert [(r.run_id, r.status) for r in second] == [
        ("fedpg-ap_seed0", "reused"),
        ("fedpg-np_seed0", "trained"),
        ("fedpg-fp_seed0", "trained"),
        ("svrpg_seed0", "trained"),
    ]
    assert "fedpg-ap_seed0" not in trained
    copy = tmp_path / "training_comparison" / "fedpg-ap_seed0"
    assert _rows(copy) == _rows(source)
    assert (copy / "model.zip").read_bytes() == (source / "model.zip").read_bytes()
    done = json.loads((copy / "DONE").read_text())
    assert done["reused_from"] == "initial_partition/e0-1_seed0" and done["run_id"] == "fedpg-ap_seed0"
    assert json.loads((copy / "config.json").read_text())["spec"]["experiment"] == "training_comparison"
    assert second[0].final_total_reward == first[1].final_total_reward
    again = run_experiment("training_comparison", "test", seeds=[0], out=tmp_path, progress=False)
    assert [r.status for r in again] == ["skipped"] * 4


def test_runs_outside_an_experiment_folder_are_never_reused(tmp_path, straight):
    # run_specs into a folder without experiment.json (not the runner's layout): no twin lookup
    results = run_specs([_spec()], tmp_path / "exp", progress=False)
    assert [r.status for r in results] == ["trained"]


def test_select_groups_keeps_the_patterns_order_and_refuses_unknown_ones():
    specs = EXPERIMENTS["byzantine"].runs("quick")
    chosen = runner.select_groups(
        specs, ["sagin-little_is_enough-momentum_*", "sagin-*-momentum_centered_clip"]
    )
    groups = list(dict.fromkeys(spec.group for spec in chosen))
    assert groups[0] == "sagin-little_is_enough-momentum_centered_clip"
    assert sorted(groups[1:]) == sorted(
        f"sagin-{attack}-momentum_centered_clip"
        for attack in ("none", "sign_flip", "random_noise", "random_action")
    )
    assert len(chosen) == 5 * 5 and len({s.run_id for s in chosen}) == len(chosen)  # each run once
    assert all(s.node_momentum == 0.9 for s in chosen)
    with pytest.raises(
        ValueError, match="pattern 'sagin-sign-flip-\\*' matches no group; groups: cartpole-none-mean"
    ):
        runner.select_groups(specs, ["sagin-sign-flip-*"])
    with pytest.raises(ValueError, match="non-empty list"):
        runner.select_groups(specs, "sagin-*")
    with pytest.raises(ValueError, match="'validation' is a validation experiment"):
        runner.run_experiment("validation", "test", out="unused", groups=["x"], progress=False)
