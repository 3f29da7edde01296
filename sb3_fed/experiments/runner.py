"""Run the experiment grid: every run of an experiment on a backend, then its validation.

:func:`run_experiment` runs an experiment's runs (:meth:`~sb3_fed.experiments.grid.Experiment.runs`)
into ``DIR/EXPERIMENT/RUN_ID`` on a backend of :data:`BACKENDS`, and then, for ``validation``, the
validation of :mod:`sb3_fed.experiments.validation`; ``system_model`` computes its env statistics.
:func:`run_all` runs the whole grid.

Backends (:mod:`~sb3_fed.experiments.backends`): ``local`` is :func:`run_local`, i.e.
:func:`run_specs` (this process, or a process pool: ``spawn`` context, one torch thread per
worker); ``ray`` is :func:`sb3_fed.distributed.ray_tune.run_backend` (one Ray Tune trial per run).
Both call the same :func:`~sb3_fed.experiments.training.run_one` for each run. The registry holds
them by import path: ``ray_tune`` imports the results and training modules, never this one, so
there is no import cycle, and Ray is imported only when its backend runs.

Ctrl-C: the worker processes ignore SIGINT and are terminated by the parent, which re-raises
:class:`KeyboardInterrupt` (the CLI prints one line and exits 130); an interrupted run resumes
from its last checkpoint when the same command runs again.

The pieces, each in its own module (all names are re-exported here):

- :mod:`~sb3_fed.experiments.results`: the results layout, ``metrics.csv``, the manifest,
  :func:`~sb3_fed.experiments.results.load_runs`;
- :mod:`~sb3_fed.experiments.models`: the run's federation and model, loading a stored model;
- :mod:`~sb3_fed.experiments.training`: one run, resumable (:func:`~sb3_fed.experiments.training.run_one`).
"""

from __future__ import annotations

import fnmatch
import multiprocessing
import os
import signal
import sys
import traceback
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import torch
from tqdm.auto import tqdm

from sb3_fed.common.checks import check_positive_int
from sb3_fed.experiments.backends import BACKENDS, Backend, get_backend, register_backend
from sb3_fed.experiments.grid import EXPERIMENTS, Budget, Experiment, RunSpec, get_budget, get_experiment
from sb3_fed.experiments.models import (
    build_model,
    load_model,
    make_run_federation,
    missing_model_hint,
    model_class,
    save_model,
)
from sb3_fed.experiments.results import (
    CHECKPOINT_FILE,
    CONFIG_FILE,
    DONE_FILE,
    MANIFEST_FILE,
    METRICS_FILE,
    MODEL_FILE,
    WALL_CLOCK_COLUMNS,
    ResultsMismatchError,
    RunData,
    RunFailedError,
    RunResult,
    check_manifest,
    check_run_dir,
    check_specs,
    experiment_dir,
    final_traces,
    final_window_mean,
    load_manifest,
    load_runs,
    metric_columns,
    metrics_row,
    read_metrics,
    read_metrics_rows,
    read_run_config,
    result_from_done,
    reuse_finished_twin,
    run_status,
    write_json,
    write_metrics,
)
from sb3_fed.experiments.training import FAULT_ENV, InjectedFault, RunRecorder, run_one
from sb3_fed.experiments.validation import run_seed_validation, run_system_model, run_validation

# --- the local backend -----------------------------------------------------------------------


def _init_worker() -> None:
    # Ctrl-C reaches the whole process group: the parent alone handles it (and terminates the
    # workers), so the terminal shows one line instead of a traceback per worker
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    torch.set_num_threads(1)
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(name, "1")
    warnings.filterwarnings("ignore", category=UserWarning)


def _terminate(pool: ProcessPoolExecutor) -> None:
    """Stop a pool's workers at once; their runs resume from their last checkpoint on the next call."""
    # The executor has no public way to stop running tasks (shutdown() waits for them, and the
    # call queue already holds the next one): terminate the processes it lists.
    for process in list(getattr(pool, "_processes", {}).values()):
        process.terminate()
    pool.shutdown(wait=True, cancel_futures=True)


def _run_task(spec_dict: dict[str, Any], run_dir: str) -> RunResult:
    """One run in a worker process (picklable arguments; errors come back as a failed result)."""
    spec = RunSpec.from_dict(spec_dict)
    try:
        return run_one(spec, run_dir)
    except ResultsMismatchError as error:
        return RunResult(spec.run_id, run_dir, "failed", error=f"{type(error).__name__}: {error}")
    except Exception as error:  # reported in the parent with the traceback's last lines
        tail = "".join(traceback.format_exception(error)[-3:]).strip()
        return RunResult(spec.run_id, run_dir, "failed", error=f"{type(error).__name__}: {error}\n{tail}")


def run_specs(
    specs: Sequence[RunSpec],
    exp_dir: str | os.PathLike,
    workers: int = 1,
    progress: bool = True,
    on_result: Callable[[RunResult], None] | None = None,
) -> list[RunResult]:
    """Run specs into ``exp_dir/RUN_ID``, in ``workers`` processes (1: in this process).

    A failed run does not stop the others; :class:`RunFailedError` lists the failures at the end.

    :param specs: the runs
    :param exp_dir: the experiment folder
    :param workers: parallel processes (``spawn``, one torch thread each)
    :param progress: show a progress bar (runs; with ``workers=1`` also the traces of the current run)
    :param on_result: called with each run's result as it finishes
    """
    workers = check_positive_int("workers", workers)
    exp_dir = Path(exp_dir)
    check_specs(specs, exp_dir)
    ids = [spec.run_id for spec in specs]
    results: list[RunResult] = []
    bar = _runs_bar(len(specs), exp_dir.name, progress)

    def done(result: RunResult) -> None:
        results.append(result)
        if result.status == "failed":  # said now, not only at the end of a grid of hours
            first = result.error.splitlines()[0] if result.error else "unknown error"
            sys.stderr.write(f"{exp_dir.name}/{result.run_id} failed ({first}); the other runs go on\n")
            sys.stderr.flush()
        if bar is not None:
            bar.set_postfix_str(f"{result.run_id}: {result.status}")
            bar.update(1)
        if on_result is not None:
            on_result(result)

    try:
        todo = []
        for spec in specs:  # finished (or reusable) runs are reported here, without starting a worker
            run_dir = exp_dir / spec.run_id
            if (run_dir / DONE_FILE).exists():
                done(result_from_done(spec, run_dir, "skipped"))
            elif (reused := reuse_finished_twin(spec, run_dir)) is not None:
                done(reused)
            else:
                todo.append(spec)
        if workers == 1 or len(todo) <= 1:
            for spec in todo:
                done(_run_inline(spec, exp_dir / spec.run_id, progress))
        elif todo:
            context = multiprocessing.get_context("spawn")
            pool = ProcessPoolExecutor(min(workers, len(todo)), mp_context=context, initializer=_init_worker)
            try:
                futures = {
                    pool.submit(_run_task, spec.to_dict(), str(exp_dir / spec.run_id)): spec for spec in todo
                }
                for future in as_completed(futures):
                    spec = futures[future]
                    try:
                        done(future.result())
                    except Exception as error:  # the worker process died (killed, out of memory)
                        done(RunResult(spec.run_id, str(exp_dir / spec.run_id), "failed", error=repr(error)))
            except BaseException:  # Ctrl-C (or an error in on_result): stop the workers now
                _terminate(pool)
                raise
            pool.shutdown()
    finally:
        if bar is not None:
            bar.close()
    order = {run_id: i for i, run_id in enumerate(ids)}
    results.sort(key=lambda r: order[r.run_id])
    failed = [r for r in results if r.status == "failed"]
    if failed:
        lines = "\n".join(f"  {r.run_id}: {r.error}" for r in failed)
        raise RunFailedError(
            f"{len(failed)} of {len(results)} runs failed in {exp_dir} (rerun the same command to resume):\n{lines}"
        )
    return results


def _run_inline(spec: RunSpec, run_dir: Path, progress: bool) -> RunResult:
    try:
        return run_one(spec, run_dir, progress=progress)
    except ResultsMismatchError as error:
        return RunResult(spec.run_id, str(run_dir), "failed", error=f"{type(error).__name__}: {error}")
    except InjectedFault:
        raise
    except Exception as error:
        tail = "".join(traceback.format_exception(error)[-3:]).strip()
        return RunResult(
            spec.run_id, str(run_dir), "failed", error=f"{type(error).__name__}: {error}\n{tail}"
        )


def _runs_bar(total: int, name: str, progress: bool) -> Any:
    if not progress or total == 0:
        return None
    return tqdm(total=total, unit="run", desc=name, file=sys.stderr)


def run_local(
    specs: Sequence[RunSpec],
    exp_dir: str | os.PathLike,
    *,
    workers: int = 1,
    progress: bool = True,
    address: str | None = None,
) -> list[RunResult]:
    """The ``local`` backend of :data:`~sb3_fed.experiments.backends.BACKENDS`: :func:`run_specs`.

    :param specs: the runs
    :param exp_dir: the experiment folder
    :param workers: parallel processes (1: this process)
    :param progress: progress bars
    :param address: a Ray option, refused here
    """
    if address is not None:
        raise ValueError(f"address={address!r} is the Ray cluster to join: it needs backend='ray'")
    return run_specs(specs, exp_dir, workers, progress)


# --- experiments ---------------------------------------------------------------------------


def run_experiment(
    experiment: str | Experiment,
    budget: str | Budget = "quick",
    seeds: int | Sequence[int] | None = None,
    out: str | os.PathLike = "results",
    workers: int = 1,
    threshold_mode: str | None = None,
    progress: bool = True,
    backend: str = "local",
    address: str | None = None,
    settings: Mapping[str, Mapping[str, Any]] | None = None,
    groups: Sequence[str] | None = None,
) -> list[RunResult]:
    """Run one experiment of :data:`~sb3_fed.experiments.grid.EXPERIMENTS` into ``out``.

    Finished runs are skipped, unfinished ones resumed from their checkpoint. ``validation``
    first runs (or skips) its source experiment, then validates the median runs;
    ``system_model`` computes its env statistics.

    :param experiment: its name
    :param budget: ``"paper"``, ``"quick"`` or ``"test"``
    :param seeds: number of seeds (or the seeds); default: the budget's
    :param out: the results folder
    :param workers: parallel processes (``backend="local"`` only)
    :param threshold_mode: ``"absolute"`` (paper) or ``"relative"`` thresholds; None: the
        experiment's own (:attr:`~sb3_fed.experiments.grid.Experiment.threshold_mode`, relative
        for ``local_learners``, absolute for the others)
    :param progress: progress bars
    :param backend: a name of :data:`BACKENDS`: ``"local"`` (this process, or ``workers``
        processes) or ``"ray"`` (one Ray Tune trial per run,
        :func:`~sb3_fed.distributed.ray_tune.run_specs_ray`); the validation and the system model
        stay in this process
    :param address: with ``backend="ray"``: the Ray cluster to join (``"auto"``), None for a local Ray
    :param settings: method -> :class:`~sb3_fed.experiments.grid.RunSpec` fields replacing the
        budget's (a hyperparameter file's, :func:`sb3_fed.experiments.hparams.settings_for`); None:
        the budget's settings, i.e. the stored grid's
    :param groups: run only the groups whose ids match one of these shell patterns
        (:func:`select_groups`), those of the first pattern first; None: every group
    :return: the runs' results (empty for ``system_model``)
    :raises ResultsMismatchError: if ``out`` holds results of another config
    :raises RunFailedError: if runs failed (the others are done)
    """
    run_backend = get_backend(backend)
    experiment = get_experiment(experiment)
    threshold_mode = experiment.mode(threshold_mode)
    budget = get_budget(budget)
    exp_dir = experiment_dir(out, experiment, threshold_mode)
    if groups is not None and experiment.kind != "training":
        raise ValueError(
            f"groups selects runs of a training experiment; {experiment.name!r} is a {experiment.kind} experiment"
        )
    if experiment.kind == "system":
        check_manifest(exp_dir, experiment.manifest(budget, threshold_mode))
        run_system_model(exp_dir, budget, progress=progress)
        return []
    if experiment.kind == "validation":
        assert experiment.source is not None
        results = run_experiment(
            experiment.source,
            budget,
            seeds,
            out,
            workers,
            threshold_mode,
            progress,
            backend,
            address,
            settings,
        )
        check_manifest(exp_dir, experiment.manifest(budget, threshold_mode))
        run_validation(out, budget, threshold_mode, progress=progress)
        run_seed_validation(out, budget, threshold_mode, progress=progress)
        return results
    specs = experiment.runs(budget, seeds, threshold_mode, settings)
    if groups is not None:  # a bad pattern fails before anything is written
        specs = select_groups(specs, groups)
    check_manifest(exp_dir, experiment.manifest(budget, threshold_mode))
    return run_backend(specs, exp_dir, workers=workers, progress=progress, address=address)


def select_groups(specs: Sequence[RunSpec], patterns: Sequence[str]) -> list[RunSpec]:
    """The runs of the groups that match ``patterns``, in the patterns' order.

    :param specs: an experiment's runs, in grid order
    :param patterns: shell patterns of group ids (``fnmatch``), e.g. ``"sagin-sign_flip-*"``; the runs
        of the first pattern's groups come first, each run once
    :return: the selected runs
    :raises ValueError: if no pattern is given, or one matches no group (the message lists the groups)
    """
    if isinstance(patterns, str) or not patterns:
        raise ValueError(f"groups must be a non-empty list of group-id patterns, got {patterns!r}")
    selected: dict[str, RunSpec] = {}
    known = list(dict.fromkeys(spec.group for spec in specs))
    for pattern in patterns:
        matched = [spec for spec in specs if fnmatch.fnmatchcase(spec.group, pattern)]
        if not matched:
            raise ValueError(f"groups: pattern {pattern!r} matches no group; groups: {', '.join(known)}")
        for spec in matched:
            selected.setdefault(spec.run_id, spec)
    return list(selected.values())


def run_all(
    budget: str | Budget = "quick",
    seeds: int | Sequence[int] | None = None,
    out: str | os.PathLike = "results",
    workers: int = 1,
    threshold_mode: str | None = None,
    progress: bool = True,
    experiments: Iterable[str] | None = None,
    backend: str = "local",
    address: str | None = None,
    settings: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, list[RunResult]]:
    """Every experiment (the whole grid); one failing experiment does not stop the others.

    ``backend``, ``address`` and ``settings`` are :func:`run_experiment`'s; with ``backend="ray"`` every
    experiment connects to Ray anew unless Ray is initialised already (the CLI keeps one
    :func:`~sb3_fed.distributed.ray_tune.ray_session` open for all of them).

    :raises RunFailedError: at the end, listing the experiments that failed
    """
    names = list(EXPERIMENTS) if experiments is None else list(experiments)
    done: dict[str, list[RunResult]] = {}
    errors = []
    for name in names:
        try:
            done[name] = run_experiment(
                name, budget, seeds, out, workers, threshold_mode, progress, backend, address, settings
            )
        except (RunFailedError, ResultsMismatchError) as error:
            errors.append(f"{name}: {error}")
    if errors:
        raise RunFailedError("\n".join(errors))
    return done


__all__ = [
    "BACKENDS",
    "CHECKPOINT_FILE",
    "CONFIG_FILE",
    "DONE_FILE",
    "FAULT_ENV",
    "MANIFEST_FILE",
    "METRICS_FILE",
    "MODEL_FILE",
    "WALL_CLOCK_COLUMNS",
    "Backend",
    "InjectedFault",
    "ResultsMismatchError",
    "RunData",
    "RunFailedError",
    "RunRecorder",
    "RunResult",
    "build_model",
    "check_manifest",
    "check_run_dir",
    "check_specs",
    "experiment_dir",
    "final_traces",
    "final_window_mean",
    "get_backend",
    "load_manifest",
    "load_model",
    "load_runs",
    "make_run_federation",
    "metric_columns",
    "metrics_row",
    "missing_model_hint",
    "model_class",
    "read_metrics",
    "read_metrics_rows",
    "read_run_config",
    "register_backend",
    "result_from_done",
    "reuse_finished_twin",
    "run_all",
    "run_experiment",
    "run_local",
    "run_one",
    "run_specs",
    "run_status",
    "save_model",
    "write_json",
    "write_metrics",
]
