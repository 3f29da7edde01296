"""`sagin-fed tune`: the study on the test budget, its run folders, resuming after a kill, the seed rule."""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

optuna = pytest.importorskip("optuna")

from optuna.trial import TrialState, create_trial  # noqa: E402

from sb3_fed.experiments import hparams as hp  # noqa: E402
from sb3_fed.experiments.results import DONE_FILE, METRICS_FILE, read_metrics  # noqa: E402
from sb3_fed.experiments.tuning import (  # noqa: E402
    ASK_LOCK_FILE,
    STUDY_LOCK_FILE,
    TUNING_VALIDATION_SEED,
    StudyConfig,
    StudyInUseError,
    ask_trial,
    baseline_params,
    draw_params,
    file_settings,
    load_study,
    recover_stale,
    run_study,
    run_trial,
    trial_seed_rates,
    trial_spec,
)

ROOT = Path(__file__).resolve().parents[2]


def _config(**changes) -> StudyConfig:
    values = dict(
        method="fedpg-ap", budget="test", seeds=(100,), n_trials=2, eval_every=20, final_eval_runs=3
    )
    values.update(changes)
    return StudyConfig(**values)


def _states(study) -> dict[str, int]:
    out: dict[str, int] = {}
    for trial in study.get_trials(deepcopy=False):
        out[trial.state.name] = out.get(trial.state.name, 0) + 1
    return out


def test_refuses_evaluation_seeds():
    with pytest.raises(ValueError, match=r"seeds \[0, 4\] belong to the evaluation grid"):
        _config(seeds=(0, 4, 100))


def test_refuses_head_for_local_learners():
    with pytest.raises(ValueError, match="apply to the native methods only"):
        _config(method="ppo-local", head="linear")


def test_recover_stale_retries_only_fully_drawn_trials(tmp_path):
    """A process killed after `ask` but before drawing: FAIL, no retry; after drawing: the same settings again."""
    config = _config()
    study = load_study(config, tmp_path)
    study.ask()  # killed before any setting was drawn
    drawn = study.ask()
    params = draw_params(drawn, config)
    assert recover_stale(study) == [0, 1]
    assert [t.state.name for t in study.trials] == ["FAIL", "FAIL", "WAITING"]
    retry = study.trials[2]
    assert retry.user_attrs["retry_of"] == 1
    assert retry.user_attrs["run_group"] == "trial0001"
    again = study.ask()
    assert again.number == 2
    assert draw_params(again, config) == params  # the enqueued settings, not a fresh draw


def test_ask_waits_for_the_study_lock(tmp_path):
    """A worker claims a trial only while it holds the study's lock (else two take the same retry)."""
    from filelock import FileLock, Timeout

    config = _config()
    study = load_study(config, tmp_path)
    study.enqueue_trial({"learning_rate": 0.01}, user_attrs={"run_group": "trial0000"})
    with FileLock(tmp_path / ASK_LOCK_FILE):
        with pytest.raises(Timeout):
            ask_trial(study, tmp_path, timeout=0.2)
        assert [t.state.name for t in study.get_trials(deepcopy=False)] == ["WAITING"]
    trial = ask_trial(study, tmp_path, timeout=5)
    assert trial.number == 0 and trial.user_attrs["run_group"] == "trial0000"
    assert [t.state.name for t in study.get_trials(deepcopy=False)] == ["RUNNING"]


def test_a_second_command_on_a_live_study_is_refused(tmp_path, capsys):
    """While a command runs a study, another must not read its running trials as a killed one's."""
    from filelock import FileLock

    from sb3_fed.cli import main

    config = _config()
    study_dir = tmp_path / config.name
    study_dir.mkdir()
    study = load_study(config, study_dir)
    running = ask_trial(study, study_dir)  # the live command's trial
    with FileLock(study_dir / STUDY_LOCK_FILE):  # held by the live command
        with pytest.raises(StudyInUseError, match="run one `sagin-fed tune` command per study"):
            run_study(config, tmp_path, progress=False)
        flags = ["--method", "fedpg-ap", "--budget", "test", "--seeds", "100", "--trials", "2"]
        assert (
            main(["tune", *flags, "--eval-every", "20", "--final-eval-runs", "3", "--out", str(tmp_path)])
            == 2
        )
        assert "is being run by another process" in capsys.readouterr().err
    # untouched: still running, nothing retried
    assert [t.state.name for t in study.get_trials(deepcopy=False)] == ["RUNNING"]
    assert running.number == 0
    # once the live command is gone (a killed one's lock goes with its process), its trial is retried
    summary = run_study(_config(n_trials=1), tmp_path, progress=False)
    assert summary["trials"] == {"FAIL": 1, "COMPLETE": 1}


def _ask_repeatedly(config_dict: dict, study_dir: str, worker: int, times: int, barrier, out) -> None:
    config = StudyConfig(**{**config_dict, "seeds": tuple(config_dict["seeds"])})
    study = load_study(config, Path(study_dir), worker=worker)
    barrier.wait()
    out.put([ask_trial(study, Path(study_dir)).user_attrs.get("run_group") for _ in range(times)])


def test_workers_asking_at_once_take_different_retries(tmp_path):
    """Two processes released together claim the waiting retries between them, none twice.

    Without the lock they took the same one in about half the runs of a single pair of asks."""
    config = _config()
    study = load_study(config, tmp_path)
    retries = [f"trial{n:04d}" for n in range(12)]
    for group in retries:
        study.enqueue_trial({}, user_attrs={"run_group": group})
    context = multiprocessing.get_context("spawn")
    barrier, out = context.Barrier(2), context.Queue()
    args = (config.to_dict(), str(tmp_path))
    processes = [context.Process(target=_ask_repeatedly, args=(*args, i, 6, barrier, out)) for i in range(2)]
    for process in processes:
        process.start()
    claimed = out.get(timeout=120) + out.get(timeout=120)
    for process in processes:
        process.join(timeout=60)
    assert sorted(claimed) == retries
    assert _states(load_study(config, tmp_path)) == {"RUNNING": 12}


def test_workers_and_resumed_processes_draw_different_settings(tmp_path):
    """Two workers loading the study at once, and a process resuming it, must not repeat a draw."""
    config = _config()
    first, second = (load_study(config, tmp_path, worker=i) for i in (0, 1))
    a, b = first.ask(), second.ask()
    drawn = [draw_params(a, config), draw_params(b, config)]
    resumed = load_study(config, tmp_path)  # worker 0 again, two trials later
    drawn.append(draw_params(resumed.ask(), config))
    rates = [d["learning_rate"] for d in drawn]
    assert len(set(rates)) == 3, rates
    # the same history and worker give the same draw (a study stays reproducible)
    other = tmp_path / "other"
    other.mkdir()
    assert draw_params(load_study(config, other).ask(), config) == drawn[0]


def test_studies_of_the_same_space_draw_apart(tmp_path):
    """Two studies that differ only in a fixed option (so in their names) draw other start-up
    settings at the same point: else one whose baseline came from the other's draw repeats it."""
    first, second = _config(), _config(lr_floor=0.1)
    assert first.name != second.name
    draws = []
    for config in (first, second):
        folder = tmp_path / config.name
        folder.mkdir()
        draws.append(draw_params(load_study(config, folder).ask(), config))
    assert draws[0]["learning_rate"] != draws[1]["learning_rate"]


def test_baseline_is_the_shipped_entry():
    """A new study tries first what a user gets today: the shipped file's entry as params."""
    name, params = baseline_params(StudyConfig(method="fedpg-ap", credit="factored"))
    assert name == "tuned-factored"
    shipped = hp.settings_for(hp.load("tuned-factored"), "paper")["fedpg-ap"]
    spec = trial_spec(StudyConfig(method="fedpg-ap", credit="factored"), params, "x", 100)
    assert spec.learning_rate == shipped["learning_rate"]
    assert (spec.output_activation, spec.credit) == ("sigmoid", "factored")
    assert spec.local_learning_rate == shipped["local_learning_rate"] and spec.iw_clip is None
    assert spec.head_gain == shipped["head_gain"] and spec.gamma == shipped["gamma"]
    # the linear head at the test budget: the stored grid's settings (untuned)
    name, params = baseline_params(_config(head="linear"))
    assert name == "untuned" and params["learning_rate"] == pytest.approx(3e-3)
    assert baseline_params(_config()) is None  # no sigmoid entry at the test budget
    assert baseline_params(_config(method="ppo-local", head=None, credit=None)) is None


def test_new_study_runs_the_baseline_first(tmp_path, capsys):
    config = _config(head="linear", n_trials=1)
    run_study(config, tmp_path, progress=True)
    assert f"{config.name}: trial 0 done: " in capsys.readouterr().out  # a line per finished trial
    trial = load_study(config, tmp_path / config.name).trials[0]
    assert trial.user_attrs["baseline"] == "untuned"
    assert trial.params == baseline_params(config)[1]


def test_a_finished_run_reports_its_stored_validations_again(tmp_path):
    """A retried trial reaching a run that is already DONE reports its learning curve and its stored final."""
    config = _config()
    params = baseline_params(_config(head="linear"))[1]
    first: list[tuple[int, float]] = []
    again: list[tuple[int, float]] = []
    judged: list[list[float]] = []
    value = run_trial(
        config, params, "trial0000", tmp_path, lambda v, step: first.append((step, v)), judged.append
    )
    assert [step for step, _ in first] == [0, 1, 2, 3]
    assert judged == [[value]]  # one seed: judged once, on its final rate
    # the model's checkpoint is not committed with a study's results: the stored final stands for it
    (tmp_path / "trial0000_seed100" / "model.zip").unlink()
    assert run_trial(config, params, "trial0000", tmp_path, lambda v, step: again.append((step, v))) == value
    assert again == first


def test_seed_rates_of_a_trial_without_the_attribute_come_from_its_run_folders(tmp_path):
    config = _config(seeds=(100, 101, 102))
    for seed, rate, runs in ((100, 500.0, 3), (101, 250.0, 3), (102, 9.0, 4)):
        run_dir = tmp_path / f"trial0003_seed{seed}"
        run_dir.mkdir()
        record = {"rate_kbps": rate, "eval_runs": runs, "seed": TUNING_VALIDATION_SEED}
        (run_dir / "tune_final.json").write_text(json.dumps(record))
    old = create_trial(state=TrialState.COMPLETE, value=1.0, user_attrs={"run_group": "trial0003"})
    # seed 102 was validated on 4 environments, not the study's 3: not this study's value
    assert trial_seed_rates(old, config, tmp_path) == [500.0, 250.0]
    new = create_trial(state=TrialState.COMPLETE, value=1.0, user_attrs={"seed_rates": [7, 8, 9]})
    assert trial_seed_rates(new, config, tmp_path) == [7.0, 8.0, 9.0]
    assert trial_seed_rates(create_trial(state=TrialState.COMPLETE, value=1.0), config, tmp_path) == []


def test_a_trial_far_behind_after_its_first_seed_is_pruned(tmp_path):
    """After the startup trials, a trial below half the best mean over its finished seeds stops there."""
    config = _config(seeds=(100, 101), n_trials=5, n_startup_trials=2)
    study_dir = tmp_path / config.name
    study_dir.mkdir()
    study = load_study(config, study_dir)
    for _ in range(2):  # two complete trials far above what the test budget reaches
        study.add_trial(
            create_trial(state=TrialState.COMPLETE, value=1e6, user_attrs={"seed_rates": [1e6, 1e6]})
        )
    run_study(config, tmp_path, progress=False)
    study = load_study(config, study_dir)
    trials = study.get_trials(deepcopy=False)
    assert [t.state.name for t in trials] == ["COMPLETE"] * 2 + ["PRUNED"] * 3
    for trial in trials[2:]:
        assert len(trial.user_attrs["seed_rates"]) == 1  # judged after its first seed
        assert (study_dir / f"trial{trial.number:04d}_seed100" / DONE_FILE).exists()
        assert not (study_dir / f"trial{trial.number:04d}_seed101").exists()  # never trained
        assert len(trial.intermediate_values) == 4  # its learning curve: the first seed's 4 validations


def test_bad_prune_share_is_refused():
    with pytest.raises(ValueError, match=r"prune_share must be a number in \(0, 1\], got 0"):
        _config(prune_share=0)


def test_study_writes_runs_and_a_loadable_file(tmp_path):
    config = _config()
    summary = run_study(config, tmp_path, progress=False)
    study_dir = tmp_path / config.name
    assert summary["trials"] == {"COMPLETE": 2}
    for number in (0, 1):
        run_dir = study_dir / f"trial{number:04d}_seed100"
        assert (run_dir / DONE_FILE).exists()
        metrics = read_metrics(run_dir / METRICS_FILE)
        assert metrics["traces"][-1] >= 80
        # a periodic validation every 20 traces of the 80: points 1-4
        lines = (run_dir / "tune_validation.csv").read_text().splitlines()
        assert len(lines) == 5
    study = load_study(config, study_dir)
    for trial in study.trials:  # one seed: the trial's value is that run's final validation
        final = json.loads((study_dir / f"trial{trial.number:04d}_seed100" / "tune_final.json").read_text())
        assert final["rate_kbps"] == pytest.approx(trial.value, rel=1e-12)
        assert final["eval_runs"] == 3
        assert (
            len([key for key in final if key.startswith("rate_kbps_node_")]) == 3
        )  # the test budget's nodes
    best = max(study.trials, key=lambda t: t.value)
    assert summary["best_value_kbps"] == pytest.approx(best.value, rel=1e-12)
    assert best.value > 0
    # the file `--hparams PATH` reads: its entry builds the best trial's run again
    loaded = hp.load(summary["hparams_file"])
    fields = hp.settings_for(loaded, "test")["fedpg-ap"]
    spec = trial_spec(config, best.params, "x", 100)
    assert spec.output_activation == "sigmoid" == fields["output_activation"]
    assert spec.learning_rate == fields["learning_rate"]
    # running again does nothing more: the study is complete
    again = run_study(config, tmp_path, progress=False)
    assert again["trials"] == {"COMPLETE": 2}
    with pytest.raises(ValueError, match="holds a study of other settings"):
        run_study(_config(eval_runs=3), tmp_path, progress=False)


@pytest.mark.slow
def test_resumes_after_the_process_is_killed(tmp_path):
    """Kill `sagin-fed tune` (SIGKILL) once its first trial is stored, run the same command again."""

    def command(trials: int) -> list[str]:
        return [
            sys.executable, "-m", "sb3_fed.cli", "tune", "--method", "fedpg-ap", "--budget", "test",
            "--trials", str(trials), "--seeds", "100", "--eval-every", "20", "--final-eval-runs", "3",
            "--out", str(tmp_path),
        ]  # fmt: skip

    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}  # its log, line by line
    config = _config(n_trials=3)
    # far more trials than it can finish before the kill: a test-budget trial takes about a second
    log = open(tmp_path / "tune.log", "wb")  # a file, not a pipe that could fill and stall it
    process = subprocess.Popen(command(200), cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    study_dir = tmp_path / config.name
    first_value = None
    try:
        deadline = time.monotonic() + 600  # generous: a loaded 2-core machine runs two slow tests at once
        while time.monotonic() < deadline and process.poll() is None:
            # touch the database only once the command has made it: optuna creates its tables on
            # connecting, and two processes creating them at once fail ("table studies already exists")
            if b"trials done;" in (tmp_path / "tune.log").read_bytes():
                try:
                    trials = load_study(config, study_dir).get_trials(deepcopy=False)
                except Exception:  # the other process is still creating the database's tables
                    trials = []
                done = [t for t in trials if t.state.name == "COMPLETE"]
                if done:
                    first_value = done[0].value
                    break
            time.sleep(0.05)
        ended = process.poll() is not None
        assert not ended, f"tune ended before the kill: {(tmp_path / 'tune.log').read_text()[-2000:]}"
    finally:
        if process.poll() is None:
            os.kill(process.pid, signal.SIGKILL)
        process.wait()
        log.close()
    assert first_value is not None, "the first trial never finished"
    finished = sum(
        t.state.name in ("COMPLETE", "PRUNED")
        for t in load_study(config, study_dir).get_trials(deepcopy=False)
    )
    target = finished + 2  # the same command with a larger --trials: two more after the kill
    subprocess.run(command(target), cwd=ROOT, env=env, check=True, capture_output=True)
    study = load_study(config, study_dir)
    states = _states(study)
    assert states.get("COMPLETE", 0) + states.get("PRUNED", 0) == target
    assert states.get("RUNNING", 0) == 0
    assert study.trials[0].state.name == "COMPLETE"
    assert study.trials[0].value == first_value  # kept, not recomputed
    retried = [t for t in study.trials if "retry_of" in t.user_attrs]
    failed = [t for t in study.trials if t.state.name == "FAIL"]
    assert len(retried) <= len(failed) <= 1  # killed mid-trial: marked failed and run again
    for trial in retried:
        assert trial.params == study.trials[trial.user_attrs["retry_of"]].params
    retried_numbers = {trial.user_attrs["retry_of"] for trial in retried}
    for trial in failed:  # retried exactly when the kill came after its settings were drawn
        assert (trial.number in retried_numbers) == bool(trial.user_attrs.get("sampled"))


@pytest.mark.parametrize("source", ["constant", "tied"])
def test_study_of_the_options_beyond_the_paper_searches_the_phase_step(tmp_path, source):
    config = _config(credit="factored-slot", flight="cartesian", phase_logits=source, n_trials=1)
    assert config.name == f"fedpg-ap-sigmoid-factored-slot-cartesian-{source}-test"
    summary = run_study(config, tmp_path, progress=False)
    assert summary["trials"] == {"COMPLETE": 1}
    trial = load_study(config, tmp_path / config.name).trials[0]
    assert 10.0 <= trial.params["phase_lr_scale"] <= 3000.0
    spec = trial_spec(config, trial.params, "x", 100)
    assert spec.env_kwargs["flight"] == "cartesian" and spec.credit == "factored-slot"
    assert (spec.phase_logits, spec.phase_lr_scale) == (source, trial.params["phase_lr_scale"])
    # the best file carries the options, so `--hparams PATH` trains the same policy
    fields = hp.settings_for(hp.load(summary["hparams_file"]), "test")["fedpg-ap"]
    assert fields["env_kwargs"]["flight"] == "cartesian" and fields["phase_logits"] == source


def test_a_study_begun_before_the_options_resumes_at_their_defaults(tmp_path):
    config = _config(n_trials=1)
    study_dir = tmp_path / config.name
    study_dir.mkdir()
    old = {k: v for k, v in config.to_dict().items() if k not in ("flight", "phase_logits")}
    (study_dir / "study.json").write_text(json.dumps({"config": old}))
    from sb3_fed.experiments.tuning import _check_study_file

    _check_study_file(study_dir, config)  # no error: the old study ran polar and state
    with pytest.raises(ValueError, match="flight differ"):
        _check_study_file(study_dir, _config(n_trials=1, flight="cartesian"))


def test_options_of_the_native_network_are_refused_for_local_learners():
    for option in ({"lr_floor": 0.1}, {"phase_logits": "tied", "element_lr_scale": 0.1}):
        with pytest.raises(
            ValueError, match="element_lr_scale and lr_floor apply to the native methods only"
        ):
            _config(method="ppo-local", head=None, credit=None, **option)
    assert _config(method="ppo-local", head=None, credit=None, flight="cartesian").flight == "cartesian"


@pytest.mark.parametrize("method", ["ppo-local", "a2c-local"])
def test_a_local_learner_study_of_the_tied_vector_searches_its_step(tmp_path, method):
    """The learners' policy has the phase vector too: a study names it and samples its step multiple."""
    config = _config(method=method, head=None, credit=None, phase_logits="tied")
    assert config.name == f"{method}-tied-test"
    params = draw_params(load_study(config, tmp_path).ask(), config)
    assert 10 <= params["phase_lr_scale"] <= 3000
    spec = trial_spec(config, params, "x", 100)
    assert (spec.phase_logits, spec.phase_lr_scale) == ("tied", params["phase_lr_scale"])
    assert "phase_logits" not in spec.local_learner_kwargs
    assert file_settings(params, config)["phase_logits"] == "tied"
    from sb3_fed.experiments.models import build_model

    learner = build_model(spec)._local_learners.learners[0]
    assert (learner.policy.phase_logits_source, learner.policy.phase_lr_scale) == (
        "tied",
        spec.phase_lr_scale,
    )


def test_a_given_baseline_file_is_tried_first_and_must_match_the_study(tmp_path):
    config = _config(credit="factored-slot", phase_logits="constant")
    entry = {"head": "sigmoid", "credit": "factored-slot", "phase_logits": "constant", "phase_lr_scale": 40.0}
    entry.update(learning_rate=0.004, gamma=0.99, iw_clip=None, adam_eps=1e-5, head_gain=0.05)
    path = tmp_path / "start.yml"
    path.write_text(hp.dump({hp.env_key("test"): {"fedpg-ap": entry}}))
    name, params = baseline_params(config, path)
    assert name == str(path)
    assert (params["learning_rate"], params["phase_lr_scale"], params["iw_clip_off"]) == (0.004, 40.0, True)
    spec = trial_spec(config, params, "x", 100)
    assert (spec.learning_rate, spec.phase_lr_scale, spec.iw_clip) == (0.004, 40.0, None)
    # another study (here: state-dependent phases) finds no entry of its own in that file
    with pytest.raises(
        ValueError, match=r"has no fedpg-ap entry at SAGIN-Hotspot-v0@test .*phase_logits=state"
    ):
        baseline_params(_config(credit="factored-slot"), path)
    entry["phase_lr_scale"] = 5000.0  # outside the searched 10-3000
    path.write_text(hp.dump({hp.env_key("test"): {"fedpg-ap": entry}}))
    with pytest.raises(ValueError, match="outside the search space"):
        baseline_params(config, path)


def _baseline_file(tmp_path, phase_logits: str, **extra):
    """A --baseline file whose FedPG-AP entry has the options (factored-slot, Cartesian flight)."""
    entry = {
        "head": "sigmoid",
        "credit": "factored-slot",
        "phase_logits": phase_logits,
        "phase_lr_scale": 40.0,
    }
    entry.update(
        learning_rate=0.004, gamma=0.99, iw_clip=None, adam_eps=1e-5, head_gain=0.05, flight="cartesian"
    )
    path = tmp_path / "start.yml"
    path.write_text(hp.dump({hp.env_key("test"): {"fedpg-ap": {**entry, **extra}}}))
    return path


def test_a_study_of_the_relative_observation_names_it_and_carries_it(tmp_path):
    config = _config(
        credit="factored-slot", flight="cartesian", observation="relative", phase_logits="constant"
    )
    assert config.name == "fedpg-ap-sigmoid-factored-slot-cartesian-relative-constant-test"
    waypoint = _config(
        credit="factored-slot", flight="waypoint", observation="relative", phase_logits="constant"
    )
    assert waypoint.name == "fedpg-ap-sigmoid-factored-slot-waypoint-relative-constant-test"
    # the paper's observation in the file is not this study's
    with pytest.raises(ValueError, match=r"observation=relative"):
        baseline_params(config, _baseline_file(tmp_path, "constant"))
    path = _baseline_file(tmp_path, "constant", observation="relative")
    name, params = baseline_params(config, path)
    assert name == str(path)
    spec = trial_spec(config, params, "x", 100)
    assert spec.env_kwargs["observation"] == "relative" and spec.env_kwargs["flight"] == "cartesian"
    assert file_settings(params, config)["observation"] == "relative"
    with pytest.raises(ValueError, match="unknown observation 'raw'; valid observations: paper, relative"):
        _config(observation="raw")
    from sb3_fed.experiments.tuning import _check_study_file

    study_dir = tmp_path / "old"
    study_dir.mkdir()
    old = {k: v for k, v in _config(n_trials=1).to_dict().items() if k != "observation"}
    (study_dir / "study.json").write_text(json.dumps({"config": old}))
    _check_study_file(study_dir, _config(n_trials=1))  # a study begun before the option ran "paper"
    with pytest.raises(ValueError, match="observation differ"):
        _check_study_file(study_dir, _config(n_trials=1, observation="relative"))


def test_a_study_of_the_offset_scale_names_it_and_carries_it(tmp_path):
    config = _config(
        credit="factored-slot",
        flight="cartesian",
        observation="relative",
        offset_scale=100,
        phase_logits="tied",
    )
    assert config.offset_scale == 100.0
    assert config.name == "fedpg-ap-sigmoid-factored-slot-cartesian-relative-offset100-tied-test"
    # a file that reads the offsets on the half-widths is another study's
    with pytest.raises(ValueError, match=r"offset_scale=100\.0"):
        baseline_params(config, _baseline_file(tmp_path, "tied", observation="relative"))
    path = _baseline_file(tmp_path, "tied", observation="relative", offset_scale=100.0)
    _, params = baseline_params(config, path)
    spec = trial_spec(config, params, "x", 100)
    assert spec.env_kwargs["offset_scale"] == 100.0
    assert file_settings(params, config)["offset_scale"] == 100.0
    with pytest.raises(ValueError, match="offset_scale applies to observation='relative' only"):
        _config(offset_scale=100)
    with pytest.raises(ValueError, match=r"offset_scale must be a number in \(0, 10000\]"):
        _config(observation="relative", offset_scale=0)
    from sb3_fed.experiments.tuning import _check_study_file

    study_dir = tmp_path / "old"
    study_dir.mkdir()
    old = {k: v for k, v in _config(n_trials=1).to_dict().items() if k != "offset_scale"}
    (study_dir / "study.json").write_text(json.dumps({"config": old}))
    _check_study_file(study_dir, _config(n_trials=1))  # a study begun before the option read the half-widths


def test_a_study_of_the_planar_line_of_sight_names_it_and_carries_it(tmp_path):
    config = _config(credit="factored-slot", flight="cartesian", los="upa", handover="elevation")
    assert config.name == "fedpg-ap-sigmoid-factored-slot-cartesian-upa-elevation-test"
    assert _config(los="upa").name == "fedpg-ap-sigmoid-joint-upa-test"
    # a file of the paper's line of sight is another study's
    with pytest.raises(ValueError, match=r"los=upa, handover=elevation"):
        baseline_params(config, _baseline_file(tmp_path, "state", phase_lr_scale=1.0))
    path = _baseline_file(tmp_path, "state", phase_lr_scale=1.0, los="upa", handover="elevation")
    _, params = baseline_params(config, path)
    spec = trial_spec(config, params, "x", 100)
    assert (spec.env_kwargs["los"], spec.env_kwargs["handover"]) == ("upa", "elevation")
    assert {k: file_settings(params, config)[k] for k in ("los", "handover")} == {
        "los": "upa",
        "handover": "elevation",
    }
    learner = _config(method="ppo-local", los="upa", handover="elevation")
    assert learner.name == "ppo-local-upa-elevation-test"
    assert trial_spec(learner, {"learning_rate": 1e-3}, "x", 100).env_kwargs["los"] == "upa"
    with pytest.raises(ValueError, match="unknown los 'ula'; valid line-of-sight models: ones, upa"):
        _config(los="ula")
    from sb3_fed.experiments.tuning import _check_study_file

    study_dir = tmp_path / "old"
    study_dir.mkdir()
    old = {k: v for k, v in _config(n_trials=1).to_dict().items() if k not in ("los", "handover")}
    (study_dir / "study.json").write_text(json.dumps({"config": old}))
    _check_study_file(study_dir, _config(n_trials=1))  # a study begun before the options ran the paper's
    with pytest.raises(ValueError, match="los differ"):
        _check_study_file(study_dir, _config(n_trials=1, los="upa"))


def test_a_study_of_another_scene_merges_into_a_file_of_its_own(tmp_path):
    # the merged file is keyed by method: the planar-array optimum must not replace the paper
    # scene's entry of the same method
    assert _config().merge_file == "tuned-sigmoid-joint.yml"
    assert _config(los="upa", handover="elevation").merge_file == "tuned-sigmoid-joint-upa-elevation.yml"
    assert _config(handover="elevation").merge_file == "tuned-sigmoid-joint-elevation.yml"
    assert _config(method="a2c-local", head=None, credit=None, los="upa").merge_file == "tuned-local-upa.yml"
    paper_scene = tmp_path / "tuned-sigmoid-joint.yml"
    paper_scene.write_text("SAGIN-Hotspot-v0@test:\n  fedpg-ap:\n    learning_rate: 0.001\n")
    before = paper_scene.read_text()
    summary = run_study(_config(n_trials=1, los="upa", handover="elevation"), tmp_path, progress=False)
    assert paper_scene.read_text() == before
    assert summary["hparams_file"] == str(tmp_path / "tuned-sigmoid-joint-upa-elevation.yml")
    fields = hp.settings_for(hp.load(summary["hparams_file"]), "test")["fedpg-ap"]
    assert (fields["env_kwargs"]["los"], fields["env_kwargs"]["handover"]) == ("upa", "elevation")


@pytest.mark.parametrize(("field", "part"), [("lr_floor", "floor0.1"), ("element_lr_scale", "element0.1")])
def test_a_fixed_step_setting_names_the_study_and_reaches_every_trial(tmp_path, field, part):
    # the decaying step (lr_floor) and the tied vector's slower offsets (element_lr_scale)
    config = _config(credit="factored-slot", flight="cartesian", phase_logits="tied", **{field: 0.1})
    assert config.name == f"fedpg-ap-sigmoid-factored-slot-cartesian-tied-{part}-test"
    # a file at the default (1) is another study's
    with pytest.raises(ValueError, match=rf"{field}=0\.1"):
        baseline_params(config, _baseline_file(tmp_path, "tied"))
    _, params = baseline_params(config, _baseline_file(tmp_path, "tied", **{field: 0.1}))
    assert field not in params  # fixed for the study, not searched
    spec = trial_spec(config, params, "x", 100)
    assert (getattr(spec, field), spec.phase_logits) == (0.1, "tied")
    assert file_settings(params, config)[field] == 0.1  # the best file trains the same runs
    for bad in (0.0, 1.5):
        with pytest.raises(ValueError, match=rf"{field} must be a number in \(0, 1\]"):
            _config(phase_logits="tied", **{field: bad})
    with pytest.raises(ValueError, match=field):
        _config(method="ppo-local", head=None, credit=None, **{field: 0.5})
    assert _config().name == "fedpg-ap-sigmoid-joint-test"  # the default keeps the earlier names
    from sb3_fed.experiments.tuning import _check_study_file

    study_dir = tmp_path / "old"
    study_dir.mkdir()
    old = {k: v for k, v in _config(n_trials=1, phase_logits="tied").to_dict().items() if k != field}
    (study_dir / "study.json").write_text(json.dumps({"config": old}))
    _check_study_file(study_dir, _config(n_trials=1, phase_logits="tied"))  # begun before the option: 1
    with pytest.raises(ValueError, match=rf"\({field} differ\)"):
        _check_study_file(study_dir, _config(n_trials=1, phase_logits="tied", **{field: 0.1}))


def test_slower_element_offsets_need_the_tied_vector():
    with pytest.raises(ValueError, match=r"element_lr_scale=0\.1 needs phase_logits='tied'"):
        _config(phase_logits="constant", element_lr_scale=0.1)
