"""The Ray Tune backend: the same results as the in-process runner, resume after a killed trial, the CLI.

Every test starts Ray (a local cluster of 2 CPUs, shared by the module) or a `sagin-fed` process
that starts its own; they are marked ``ray`` and run by ``make test-scale`` and CI.
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.ray
ray = pytest.importorskip("ray")
tune = pytest.importorskip("ray.tune")

from sb3_fed.cli import main  # noqa: E402
from sb3_fed.distributed.ray_tune import run_specs_ray, tune_path  # noqa: E402
from sb3_fed.experiments.grid import EXPERIMENTS  # noqa: E402
from sb3_fed.experiments.runner import (  # noqa: E402
    FAULT_ENV,
    WALL_CLOCK_COLUMNS,
    RunFailedError,
    read_metrics,
    read_metrics_rows,
    run_specs,
)

ROOT = Path(__file__).resolve().parents[2]
#: one group of the thresholds experiment, 2 seeds, quick budget: 22-24 epochs, a checkpoint every 5
SPECS = [s for s in EXPERIMENTS["thresholds"].runs("quick", seeds=2) if s.group == "t2.5-3.0"]


def _env() -> dict[str, str]:
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    env.pop(FAULT_ENV, None)
    return env


def assert_same_metrics(run_dir: Path, reference: Path, min_epochs: int = 20) -> None:
    """Every numeric column of metrics.csv equal, bit for bit, but the wall clock."""
    got, want = read_metrics(run_dir), read_metrics(reference)
    assert list(got) == list(want)
    assert len(got["epoch"]) == len(want["epoch"]) >= min_epochs
    for column in want:
        if column not in WALL_CLOCK_COLUMNS:
            assert np.array_equal(got[column], want[column], equal_nan=True), column


@pytest.fixture(scope="module")
def ray_cluster():
    """A local Ray of 2 CPUs for the module (2 trials at once)."""
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    if ray.is_initialized():  # left by another module: this one needs its own 2 CPUs
        ray.shutdown()
    with warnings.catch_warnings():  # a FutureWarning of Ray about GPU env vars
        warnings.simplefilter("ignore", FutureWarning)
        ray.init(num_cpus=2, include_dashboard=False, logging_level=logging.WARNING, log_to_driver=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The same runs by the in-process runner (the reference of every comparison)."""
    exp_dir = tmp_path_factory.mktemp("inline")
    results = run_specs(SPECS, exp_dir, workers=1, progress=False)
    assert [r.status for r in results] == ["trained", "trained"]
    return exp_dir


def test_a_sweep_gives_the_in_process_runners_results(ray_cluster, reference, tmp_path):
    exp_dir = tmp_path / "thresholds"
    results = run_specs_ray(SPECS, exp_dir, progress=False)
    assert [r.run_id for r in results] == ["t2.5-3.0_seed0", "t2.5-3.0_seed1"]
    assert [r.status for r in results] == ["trained", "trained"]
    inline = {r.run_id: r for r in run_specs(SPECS, reference, progress=False)}  # skipped: read back
    for spec, result in zip(SPECS, results):
        run_dir = exp_dir / spec.run_id
        assert sorted(p.name for p in run_dir.iterdir()) == [
            "DONE",
            "config.json",
            "metrics.csv",
            "model.zip",
        ]
        assert_same_metrics(run_dir, reference / spec.run_id)
        assert (result.epochs, result.traces) == (inline[spec.run_id].epochs, inline[spec.run_id].traces)
        assert result.final_total_reward == inline[spec.run_id].final_total_reward
        # Tune got a report at every checkpoint (epochs 5, 10, ...) and a last one at the end
        reports = [json.loads(line) for line in (tune_path(exp_dir) / spec.run_id / "result.json").open()]
        assert [r["epoch"] for r in reports] == [*range(5, result.epochs + 1, 5), result.epochs]
        assert reports[-1]["finished"] and reports[-1]["traces"] == result.traces
        assert reports[0]["total_reward"] == read_metrics(run_dir)["total_reward"][4]
        # Tune keeps only its latest checkpoint, the small final one (no copy of the model left)
        (kept,) = sorted((tune_path(exp_dir) / spec.run_id).glob("checkpoint_*"))
        assert sorted(p.name for p in kept.iterdir()) == ["DONE", "config.json", "metrics.csv"]
    before = {p: p.stat().st_mtime_ns for p in exp_dir.rglob("*") if p.is_file()}
    again = run_specs_ray(SPECS, exp_dir, progress=False)  # finished runs: no trial at all
    assert [r.status for r in again] == ["skipped", "skipped"]
    assert [r.final_total_reward for r in again] == [r.final_total_reward for r in results]
    assert {p: p.stat().st_mtime_ns for p in exp_dir.rglob("*") if p.is_file()} == before
    # another seed: the stored sweep (all finished) is not restored, a fresh one runs only the new run
    (third,) = [s for s in EXPERIMENTS["thresholds"].runs("quick", seeds=[2]) if s.group == "t2.5-3.0"]
    more = run_specs_ray([*SPECS, third], exp_dir, progress=False)
    assert [r.status for r in more] == ["skipped", "skipped", "trained"] and more[2].epochs >= 20
    trials = sorted(p.name for p in tune_path(exp_dir).iterdir() if p.is_dir())
    assert trials == ["t2.5-3.0_seed2"]


def test_killed_trials_resume_from_their_checkpoints(ray_cluster, reference, tmp_path, monkeypatch):
    """SIGKILL of both trials' processes after epoch 7 (checkpoint at 5), then the same call again."""
    exp_dir = tmp_path / "thresholds"
    monkeypatch.setenv(FAULT_ENV, "7:kill")
    with pytest.raises(RunFailedError, match=r"2 of 2 runs failed .*rerun the same command") as failure:
        run_specs_ray(SPECS, exp_dir, progress=False)
    assert all(spec.run_id in str(failure.value) for spec in SPECS)
    crashed = {}
    for spec in SPECS:
        run_dir = exp_dir / spec.run_id
        crashed[spec.run_id] = read_metrics_rows(run_dir / "metrics.csv")
        assert len(crashed[spec.run_id]) == 7 and (run_dir / "checkpoint.zip").exists()
        assert not (run_dir / "DONE").exists()
    assert tune.Tuner.can_restore(tune_path(exp_dir))
    # the second run's folder as on a node that never saw it: only Tune's checkpoint can resume it
    (exp_dir / SPECS[1].run_id / "checkpoint.zip").unlink()
    (exp_dir / SPECS[1].run_id / "metrics.csv").unlink()
    restores = []
    original = tune.Tuner.restore

    def restore(*args, **kwargs):
        restores.append(kwargs)
        return original(*args, **kwargs)

    monkeypatch.setattr(tune.Tuner, "restore", restore)
    monkeypatch.delenv(FAULT_ENV)
    results = run_specs_ray(SPECS, exp_dir, progress=False)
    assert [r.status for r in results] == ["resumed", "resumed"]
    assert [k.get("resume_errored") for k in restores] == [True]
    for spec in SPECS:
        run_dir = exp_dir / spec.run_id
        assert json.loads((run_dir / "DONE").read_text())["resumed"] is True
        assert_same_metrics(run_dir, reference / spec.run_id)
        # epochs 1-5 (up to the checkpoint) were kept, wall clock and all: only 6 onwards were recomputed
        rows = read_metrics_rows(run_dir / "metrics.csv")
        assert rows[:5] == crashed[spec.run_id][:5] and rows[5:7] != crashed[spec.run_id][5:7]
        assert not (run_dir / "checkpoint.zip").exists()
        reports = [json.loads(line) for line in (tune_path(exp_dir) / spec.run_id / "result.json").open()]
        # the first attempt's report at epoch 5, then the resumed trial's from epoch 10 on
        assert [r["epoch"] for r in reports] == [5, *range(10, len(rows) + 1, 5), len(rows)]


def test_sagin_fed_run_backend_ray_end_to_end(ray_cluster, tmp_path, capsys):
    """`sagin-fed run --backend ray` in its own process: on a Ray of its own, then joining the
    module's Ray with --address (its trials import the driver's code, shipped by Ray); the
    local runner gives the same metrics and skips the runs."""
    argv = ["run", "initial_partition", "--budget", "test", "--seeds", "1", "--no-progress"]
    command = [sys.executable, "-m", "sb3_fed.cli", *argv, "--backend", "ray"]
    address = ray.get_runtime_context().gcs_address
    for out, extra in ((tmp_path / "own", []), (tmp_path / "joined", ["--address", address])):
        done = subprocess.run(
            [*command, "--out", str(out), *extra], env=_env(), capture_output=True, text=True, timeout=300
        )
        assert done.returncode == 0, done.stderr[-3000:]
        assert f"initial_partition: 3 trained -> {out / 'initial_partition'}" in done.stdout
        assert (out / "initial_partition" / ".ray" / "tune").is_dir()
    local = tmp_path / "local"
    assert main([*argv, "--out", str(local)]) == 0  # the in-process runner into another folder
    for run_id in ("e0-0_seed0", "e0-1_seed0", "e0-2_seed0"):
        for out in ("own", "joined"):
            assert_same_metrics(
                tmp_path / out / "initial_partition" / run_id, local / "initial_partition" / run_id, 3
            )
    capsys.readouterr()
    assert (
        main([*argv, "--out", str(tmp_path / "own")]) == 0
    )  # one results folder, whichever backend wrote it
    assert "initial_partition: 3 skipped" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--backend", "ray", "--workers", "2"], "--workers applies to --backend local"),
        (["--address", "auto"], "--address is the Ray cluster to join: it needs --backend ray"),
    ],
)
def test_flags_that_do_not_fit_the_backend_are_refused(tmp_path, capsys, extra, message):
    assert main(["run", "thresholds", "--budget", "test", "--out", str(tmp_path), *extra]) == 2
    assert message in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_without_ray_the_backend_says_how_to_install_it(tmp_path, capsys, monkeypatch):
    for name in ("ray", "ray.tune"):
        monkeypatch.setitem(sys.modules, name, None)  # as if the [ray] extra were not installed
    assert main(["run", "thresholds", "--budget", "test", "--out", str(tmp_path), "--backend", "ray"]) == 2
    err = capsys.readouterr().err
    assert 'pip install -e ".[ray]"' in err and "sagin-fed run: error:" in err
    assert list(tmp_path.iterdir()) == []


def test_the_local_runner_never_imports_ray(tmp_path):
    code = (
        "import sys\n"
        "from sb3_fed import cli\n"
        "import sb3_fed.distributed.ray_tune\n"
        "assert cli.main(['run', 'initial_partition', '--budget', 'test', '--seeds', '1', "
        f"'--out', {str(tmp_path)!r}, '--no-progress']) == 0\n"
        "print(sorted(m for m in sys.modules if m == 'ray' or m.startswith('ray.')))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], env=_env(), capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.splitlines()[-1] == "[]"
    assert not (tmp_path / "initial_partition" / ".ray").exists()


def test_tune_on_ray_prunes_on_whole_seeds_and_writes_the_best_file(ray_cluster, tmp_path):
    """`sagin-fed tune --backend ray`: Tune's TPE and ASHA over seeds, the local backend's run folders."""
    pytest.importorskip("optuna")
    from sb3_fed.experiments import hparams as hp
    from sb3_fed.experiments.tuning import StudyConfig, run_study_ray

    config = StudyConfig(
        method="fedpg-ap", budget="test", seeds=(100, 101), n_trials=2, eval_every=20, final_eval_runs=3
    )
    summary = run_study_ray(config, tmp_path)
    study_dir = tmp_path / config.name
    assert summary["trials"] == 2
    groups = sorted({p.name.rsplit("_seed", 1)[0] for p in study_dir.glob("ray-*_seed100")})
    assert len(groups) == 2
    values = []
    for group in groups:  # seed 100 always trained; seed 101 unless ASHA stopped the trial there
        finals = [
            json.loads((study_dir / f"{group}_seed{seed}" / "tune_final.json").read_text())["rate_kbps"]
            for seed in (100, 101)
            if (study_dir / f"{group}_seed{seed}" / "tune_final.json").exists()
        ]
        assert 1 <= len(finals) <= 2
        if len(finals) == 2:
            values.append(float(np.mean(finals)))
    assert values, "ASHA stops at most the lower half of a rung: one trial finishes both seeds"
    assert summary["best_value_kbps"] == pytest.approx(max(values), rel=1e-12)
    loaded = hp.load(study_dir / "best.yml")
    assert hp.settings_for(loaded, "test")["fedpg-ap"]["output_activation"] == "sigmoid"
