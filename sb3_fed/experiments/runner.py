"""Run the experiment grid: one folder per run, resumable, skipped once finished, in parallel.

Results layout (``DIR`` is ``--out``)::

    DIR/EXPERIMENT/experiment.json      the experiment's manifest (budget, groups, windows, version)
    DIR/EXPERIMENT/RUN_ID/config.json   the RunSpec, its config hash and CONFIG_VERSION
    DIR/EXPERIMENT/RUN_ID/metrics.csv   one row per epoch (columns: :func:`metric_columns`)
    DIR/EXPERIMENT/RUN_ID/checkpoint.zip  the latest checkpoint (only while the run is unfinished)
    DIR/EXPERIMENT/RUN_ID/model.zip     the final model (``FedPG.load`` / ``IndependentSVRPG.load``)
    DIR/EXPERIMENT/RUN_ID/DONE          written last: the run's summary (JSON)
    DIR/EXPERIMENT/.ray/tune/           Ray Tune's own state (``--backend ray`` only; nothing reads it)

``EXPERIMENT`` is the experiment's name, or ``NAME-relative`` for relative thresholds;
``RUN_ID`` is ``GROUP_seedS`` (e.g. ``fedpg-ap_seed0``, ``t2.5-3.0_seed3``, ``e0-2_seed1``).

How a run proceeds (:func:`run_one`):

- A run folder with ``DONE`` and the same config hash is skipped: nothing is recomputed.
- A folder whose ``config.json`` has another config hash or :data:`~sb3_fed.experiments.grid.CONFIG_VERSION`
  (or an experiment folder of another budget or threshold mode) is refused with
  :class:`ResultsMismatchError`: results of different configs are never mixed.
- A run that another experiment of the same results folder has finished with the same config
  hash (FedPG-AP with (2.5, 3.0) and e0 = 1 is in ``training_comparison``, ``thresholds`` and
  ``initial_partition``) is copied, not retrained (:func:`reuse_finished_twin`, status ``"reused"``).
- Otherwise it trains, recording every epoch's metrics (the ``on_epoch_end`` hook of a
  :class:`~sb3_fed.callbacks.FedCallback`, i.e. FedPG's logger keys) and rewriting
  ``metrics.csv`` atomically after each epoch; every ``checkpoint_every`` epochs it saves the
  model (``save()``: policies, optimizers, partition, counters, random generator) to
  ``checkpoint.zip``. A killed run restarts from its last checkpoint: ``load()`` then
  ``learn(reset_num_timesteps=False)``, which continues bit for bit on CPU with the same
  thread count; the metrics rows after the checkpoint are dropped and recomputed, so the final
  ``metrics.csv`` equals an uninterrupted run's (the wall-clock column ``wall_time_s`` aside).
  Local-learner runs (``ppo-local``, ``a2c-local``) train in one ``learn()`` call per checkpoint
  interval (their learners restart episodes at each call), so resuming is exact for them too.
- Every file is written with :func:`sagin_envs.files.atomic_path` (temp file, then rename).

:func:`run_experiment` runs an experiment's runs, with ``workers > 1`` in a process pool
(``spawn`` context, one torch thread per worker) or, with ``backend="ray"``, as Ray Tune trials
(:mod:`sb3_fed.distributed.ray_tune`, the same :func:`run_one` in each), and then, for ``validation``, the validation of
:mod:`sb3_fed.experiments.validation`; ``system_model`` computes its env statistics.

Fault injection (tests only): with ``SB3_FED_INJECT_FAULT=K`` a run raises
:class:`InjectedFault` right after epoch K's metrics are written; ``K:kill`` kills its process
with SIGKILL instead (no clean-up at all).
"""

from __future__ import annotations

import csv
import io
import json
import math
import multiprocessing
import os
import platform
import shutil
import signal
import sys
import time
import traceback
import warnings
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sagin_envs.files import atomic_path
from sb3_fed.callbacks import EpochData, FedCallback
from sb3_fed.experiments.grid import (
    CONFIG_VERSION,
    EXPERIMENTS,
    METHODS,
    PAPER_FINAL_TRACES,
    PAPER_TRACES,
    Budget,
    Experiment,
    RunSpec,
    get_budget,
    get_experiment,
    local_learner_available,
)

CONFIG_FILE, METRICS_FILE, CHECKPOINT_FILE, MODEL_FILE, DONE_FILE = (
    "config.json",
    "metrics.csv",
    "checkpoint.zip",
    "model.zip",
    "DONE",
)
MANIFEST_FILE = "experiment.json"
#: metrics columns that depend on the wall clock (left out of exact comparisons)
WALL_CLOCK_COLUMNS = ("wall_time_s",)
FAULT_ENV = "SB3_FED_INJECT_FAULT"
#: where the runs of an experiment train: ``local`` (this process or a process pool) or ``ray``
#: (Ray Tune trials, :mod:`sb3_fed.distributed.ray_tune`, needs the ``[ray]`` extra)
BACKENDS = ("local", "ray")
_PREFIXES = ("rollout/", "train/", "fed/", "time/")
_SKIPPED_KEYS = ("time/epochs",)


class ResultsMismatchError(ValueError):
    """A results folder was written by another config (version, hash, budget or threshold mode)."""


class LocalLearnerUnavailable(RuntimeError):
    """``ppo-local`` / ``a2c-local`` need ``FedPG(local_learner=...)``, which this FedPG lacks."""


class InjectedFault(RuntimeError):
    """Raised by the test-only fault injection (:data:`FAULT_ENV`)."""


class RunFailedError(RuntimeError):
    """One or more runs of :func:`run_experiment` failed; the message lists them."""


@dataclass
class RunResult:
    """
    What one run did.

    :param run_id: the run's folder name
    :param run_dir: the run's folder
    :param status: ``"trained"``, ``"resumed"``, ``"skipped"`` (finished before), ``"reused"``
        (the finished run of the same config in another experiment folder, copied) or ``"failed"
    :param epochs: epochs in ``metrics.csv``
    :param traces: traces sampled (local and master)
    :param final_total_reward: mean total reward over the final window
    :param wall_time_s: training wall time in seconds (all attempts together)
    :param error: the error message of a failed run
    """

    run_id: str
    run_dir: str
    status: str
    epochs: int = 0
    traces: int = 0
    final_total_reward: float = float("nan")
    wall_time_s: float = 0.0
    error: str = ""


# --- metrics -----------------------------------------------------------------------------------


def metric_columns(n_nodes: int) -> list[str]:
    """The fixed leading columns of ``metrics.csv`` for ``n_nodes`` nodes (other logged keys follow).

    ``epoch``, ``traces``, ``timesteps``, ``total_reward`` (mean over nodes of the mean total
    reward of the local traces), ``total_reward_node_{n}``, ``local_loss``, ``master_loss``,
    ``grad_distance_mean``, ``median_node``, ``distance_to_median_node_{n}``,
    ``partition_node_{n}``, ``threshold_close``, ``threshold_far``, ``grad_norm_mean``,
    ``inner_loop_length``, ``iw_max``, ``iw_ess``, ``n_updates``, ``wall_time_s``. A value FedPG did
    not log that epoch (e.g. ``master_loss`` when M = 0) is an empty cell (NaN when read).

    :param n_nodes: N
    """
    nodes = range(n_nodes)
    return [
        "epoch",
        "traces",
        "timesteps",
        "total_reward",
        *(f"total_reward_node_{n}" for n in nodes),
        "local_loss",
        "master_loss",
        "grad_distance_mean",
        "median_node",
        *(f"distance_to_median_node_{n}" for n in nodes),
        *(f"partition_node_{n}" for n in nodes),
        "threshold_close",
        "threshold_far",
        "grad_norm_mean",
        "inner_loop_length",
        "iw_max",
        "iw_ess",
        "n_updates",
        "wall_time_s",
    ]


def _column_name(key: str) -> str:
    for prefix in _PREFIXES:
        if key.startswith(prefix):
            return key[len(prefix) :]
    return key.replace("/", "_")


def metrics_row(data: EpochData, wall_time_s: float) -> dict[str, Any]:
    """One ``metrics.csv`` row of an epoch: its counters, FedPG's logger keys as columns, the wall time.

    :param data: the ``on_epoch_end`` hook's data
    :param wall_time_s: training wall time so far, in seconds
    """
    row: dict[str, Any] = {"epoch": data.epoch, "traces": data.num_traces, "timesteps": data.num_timesteps}
    for key, value in data.metrics.items():
        if key not in _SKIPPED_KEYS:
            row[_column_name(key)] = value
    row["wall_time_s"] = round(wall_time_s, 3)
    return row


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool | np.bool_):
        return str(int(value))
    if isinstance(value, int | np.integer):
        return str(int(value))
    value = float(value)
    return "" if math.isnan(value) else repr(value)


def write_metrics(path: str | os.PathLike, rows: Sequence[dict[str, Any]], n_nodes: int) -> None:
    """Write ``rows`` as ``metrics.csv`` atomically (floats as ``repr``: they read back exactly).

    :param path: destination
    :param rows: one dict per epoch (column -> value)
    :param n_nodes: N, for the fixed columns
    """
    columns = metric_columns(n_nodes)
    extra = sorted({key for row in rows for key in row} - set(columns))
    columns += extra
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_cell(row.get(column)) for column in columns])


def read_metrics_rows(path: str | os.PathLike) -> list[dict[str, str]]:
    """``metrics.csv`` as a list of rows (strings, as stored)."""
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def read_metrics(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """``metrics.csv`` as columns: column name -> float64 array (empty cells are NaN).

    :param path: a ``metrics.csv`` or the run folder holding it
    """
    path = Path(path)
    if path.is_dir():
        path = path / METRICS_FILE
    if not path.exists():
        raise FileNotFoundError(f"no metrics at {path}: the run has not started (run `sagin-fed run` first)")
    rows = read_metrics_rows(path)
    with open(path, newline="") as handle:
        header = next(csv.reader(handle), [])
    return {
        column: np.array(
            [float(row[column]) if row[column] != "" else np.nan for row in rows], dtype=np.float64
        )
        for column in header
    }


def final_window_mean(metrics: dict[str, np.ndarray], column: str, final_traces: int) -> float:
    """Mean of ``column`` over the epochs in the final window (traces >= last - final_traces).

    This is the "final total reward" that ranks runs (median and worst run, validation).

    :param metrics: :func:`read_metrics` columns
    :param column: e.g. ``"total_reward"``
    :param final_traces: width of the window in traces (the budget's :attr:`~Budget.final_traces`)
    """
    traces, values = metrics["traces"], metrics[column]
    if traces.size == 0:
        return float("nan")
    keep = traces >= traces[-1] - final_traces
    return float(np.nanmean(values[keep]))


# --- building a run ------------------------------------------------------------------------


def make_run_federation(spec: RunSpec) -> Any:
    """The run's federation: ``make_federation(n_hotspots, seed=federation_seed, **env_kwargs)``;
    for a local-learner method wrapped by ``flatten_hybrid_federation`` (stock SB3 algorithms take
    the hybrid action as a Box).

    :param spec: the run
    """
    from sagin_envs.federation import make_federation

    federation = make_federation(n_hotspots=spec.n_hotspots, seed=spec.federation_seed, **spec.env_kwargs)
    if "local_learner" in METHODS[spec.method][1] and local_learner_available():
        from sb3_fed.local_learners import flatten_hybrid_federation

        federation = flatten_hybrid_federation(federation)
    return federation


def model_class(method: str) -> type:
    """The algorithm class of ``method``: :class:`~sb3_fed.IndependentSVRPG` for ``svrpg``, else FedPG.

    :param method: one of :data:`~sb3_fed.experiments.grid.METHODS`
    """
    from sb3_fed.fedpg import FedPG, IndependentSVRPG

    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; valid methods: {', '.join(METHODS)}")
    return IndependentSVRPG if method == "svrpg" else FedPG


def build_model(spec: RunSpec, federation: Any = None, verbose: int = 0) -> Any:
    """A new model for ``spec`` on its federation.

    :param spec: the run
    :param federation: the federation (default: :func:`make_run_federation`)
    :param verbose: the model's verbosity
    """
    settings = dict(METHODS[spec.method][1])
    learner = settings.pop("local_learner", None)
    if learner is not None:
        if not local_learner_available():
            raise LocalLearnerUnavailable(
                f"method {spec.method!r} needs FedPG(local_learner=...), which this version of sb3_fed "
                f"does not have yet; run the GPOMDP methods ({', '.join(m for m in METHODS if 'local' not in m)})"
            )
        import stable_baselines3

        settings["local_learner"] = getattr(stable_baselines3, learner)
        settings["local_learner_kwargs"] = dict(spec.local_learner_kwargs)
        settings["local_learner_n_envs"] = spec.local_learner_n_envs
        settings["master"] = None  # the SVRPG master needs a FedPolicy; FedAvg-style server step
    federation = make_run_federation(spec) if federation is None else federation
    common = dict(
        local_batch=spec.local_batch,
        master_batch=spec.master_batch,
        learning_rate=spec.learning_rate,
        gamma=spec.gamma,
        policy_kwargs=dict(net_arch=list(spec.net_arch)),
        seed=spec.seed,
        verbose=verbose,
        device="cpu",
    )
    cls = model_class(spec.method)
    if spec.method == "svrpg":
        return cls("HybridMlpPolicy", federation, **common)
    return cls(
        "HybridMlpPolicy",
        federation,
        e0=spec.e0,
        thresholds=spec.thresholds,
        threshold_mode=spec.threshold_mode,
        **settings,
        **common,
    )


def load_model(run_dir: str | os.PathLike, file: str = MODEL_FILE, env: Any = None) -> tuple[Any, RunSpec]:
    """Load a run's model (``model.zip`` or ``checkpoint.zip``) with the right class.

    :param run_dir: the run folder (with ``config.json``)
    :param file: which model file
    :param env: the federation to continue on, or None (prediction only)
    :return: the model and the run's spec
    """
    run_dir = Path(run_dir)
    spec = read_run_config(run_dir)
    if not (run_dir / file).exists():
        raise FileNotFoundError(f"{run_dir / file} does not exist: {missing_model_hint(spec)}")
    return model_class(spec.method).load(run_dir / file, env=env, device="cpu"), spec


def missing_model_hint(spec: RunSpec) -> str:
    """Why a finished run can lack its model, and how to get one (for error messages)."""
    command = (
        f"sagin-fed run {spec.experiment} --budget {spec.budget} --out NEW_DIR"
        if spec.experiment in EXPERIMENTS
        else "sagin-fed train with the run's settings"
    )
    return (
        "models are not stored with committed results (config.json, metrics.csv and DONE are); "
        f"train the run on this machine: {command} (on another machine float rounding differs, so the "
        "new run will not repeat the stored metrics exactly)"
    )


# --- the run folder ------------------------------------------------------------------------


def read_run_config(run_dir: str | os.PathLike) -> RunSpec:
    """The :class:`RunSpec` stored in a run folder's ``config.json``.

    :param run_dir: the run folder
    """
    path = Path(run_dir) / CONFIG_FILE
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist: {run_dir} is not a run folder")
    data = json.loads(path.read_text())
    if data.get("config_version") != CONFIG_VERSION:
        raise ResultsMismatchError(
            f"{path} was written by config version {data.get('config_version')!r}, this is version "
            f"{CONFIG_VERSION}: its results are not comparable; use another --out folder or delete it"
        )
    return RunSpec.from_dict(data["spec"])


def _config_record(spec: RunSpec) -> dict[str, Any]:
    import torch

    import sb3_fed

    return {
        "config_version": CONFIG_VERSION,
        "config_hash": spec.config_hash(),
        "run_id": spec.run_id,
        "spec": spec.to_dict(),
        "versions": {
            "sb3_fed": sb3_fed.__version__,
            "torch": torch.__version__,
            "numpy": np.__version__,
            "python": platform.python_version(),
        },
    }


def _write_json(path: Path, data: Any) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")


def check_run_dir(run_dir: Path, spec: RunSpec) -> None:
    """Refuse a run folder written by another config; create ``config.json`` in a new one.

    :raises ResultsMismatchError: if ``config.json`` holds another version or config hash
    """
    path = run_dir / CONFIG_FILE
    if path.exists():
        try:
            stored = json.loads(path.read_text())
        except json.JSONDecodeError as error:
            raise ResultsMismatchError(
                f"{path} is not valid JSON ({error}); delete the folder to rerun"
            ) from None
        version, digest = stored.get("config_version"), stored.get("config_hash")
        if version != CONFIG_VERSION:
            raise ResultsMismatchError(
                f"{run_dir} holds results of config version {version!r}, this is version {CONFIG_VERSION}: "
                "they are not mixed in; use another --out folder or delete this one"
            )
        if digest != spec.config_hash():
            stored_spec = stored.get("spec", {})
            changed = sorted(
                key
                for key, value in spec.fingerprint().items()
                if key != "config_version" and stored_spec.get(key) != value
            )
            raise ResultsMismatchError(
                f"{run_dir} holds results of another config (hash {digest}, this run's is {spec.config_hash()}; "
                f"differing settings: {', '.join(changed) or 'unknown'}): they are not mixed in; "
                "use another --out folder or delete this one"
            )
        return
    run_dir.mkdir(parents=True, exist_ok=True)
    _write_json(path, _config_record(spec))


def check_manifest(exp_dir: Path, manifest: dict[str, Any]) -> None:
    """Refuse an experiment folder of another version, budget or threshold mode; else write the manifest.

    :raises ResultsMismatchError: on a mismatch
    """
    path = exp_dir / MANIFEST_FILE
    if path.exists():
        stored = json.loads(path.read_text())
        for key in ("config_version", "experiment", "budget", "threshold_mode", "total_traces"):
            if stored.get(key) != manifest.get(key):
                raise ResultsMismatchError(
                    f"{exp_dir} holds results with {key}={stored.get(key)!r}, this run has {key}={manifest.get(key)!r}: "
                    "they are not mixed in; use another --out folder or delete this one"
                )
        if stored == manifest:
            return
    _write_json(path, manifest)


def run_status(run_dir: str | os.PathLike) -> str:
    """``"done"``, ``"partial"`` (started, resumable) or ``"new"``.

    :param run_dir: the run folder
    """
    run_dir = Path(run_dir)
    if (run_dir / DONE_FILE).exists():
        return "done"
    if (run_dir / CHECKPOINT_FILE).exists() or (run_dir / METRICS_FILE).exists():
        return "partial"
    return "new"


# --- the recorder ------------------------------------------------------------------------


def _fault_epoch() -> tuple[int | None, str]:
    text = os.environ.get(FAULT_ENV, "").strip()
    if not text:
        return None, ""
    epoch, _, mode = text.partition(":")
    return int(epoch), mode.strip()


class RunRecorder(FedCallback):
    """
    Records every epoch's metrics to ``metrics.csv`` and checkpoints the model every K epochs.

    The metrics come from FedPG's ``on_epoch_end`` hook (its logger keys without the
    ``rollout/``, ``train/``, ``fed/``, ``time/`` prefixes). Files are written in SB3's ``on_step``,
    which FedPG calls once per epoch after the global update, so a checkpoint holds the exact
    state an uninterrupted run has at the start of the next epoch.

    :param run_dir: the run folder
    :param n_nodes: N
    :param checkpoint_every: epochs between checkpoints
    :param rows: metrics rows of the epochs before (when resuming)
    :param wall_offset: wall time of those epochs, in seconds
    :param progress: a tqdm bar to update with the traces (or None)
    :param stop_at_checkpoint: end ``learn()`` after each checkpoint (training goes on in a new call)
    :param on_checkpoint: called with the epoch's metrics row right after each checkpoint is written
        (``checkpoint.zip`` and ``metrics.csv`` on disk), e.g. to report it to Ray Tune
    """

    def __init__(
        self,
        run_dir: Path,
        n_nodes: int,
        checkpoint_every: int,
        rows: list[dict[str, Any]] | None = None,
        wall_offset: float = 0.0,
        progress: Any = None,
        stop_at_checkpoint: bool = False,
        on_checkpoint: Callable[[dict[str, Any]], None] | None = None,
    ) -> None:
        super().__init__()
        self.run_dir = run_dir
        self.n_nodes = n_nodes
        self.checkpoint_every = checkpoint_every
        self.rows: list[dict[str, Any]] = list(rows or [])
        self.wall_offset = wall_offset
        self.progress = progress
        self.stop_at_checkpoint = stop_at_checkpoint
        self.on_checkpoint = on_checkpoint
        self._start = time.perf_counter()
        self._pending = False
        self._fault = _fault_epoch()

    def _on_epoch_end(self, data: EpochData) -> bool:
        self.rows.append(metrics_row(data, self.wall_offset + time.perf_counter() - self._start))
        self._pending = True
        return True

    def _on_step(self) -> bool:
        if not self._pending:
            return True
        self._pending = False
        epoch = int(self.rows[-1]["epoch"])
        write_metrics(self.run_dir / METRICS_FILE, self.rows, self.n_nodes)
        checkpoint = epoch % self.checkpoint_every == 0
        if checkpoint:
            save_model(self.model, self.run_dir / CHECKPOINT_FILE)
            if self.on_checkpoint is not None:  # before the fault injection: a crash keeps its checkpoint
                self.on_checkpoint(dict(self.rows[-1]))
        if self.progress is not None:
            self.progress.update(int(self.rows[-1]["traces"]) - self.progress.n)
        fault_epoch, mode = self._fault
        if fault_epoch is not None and epoch == fault_epoch:
            if mode == "kill":
                os.kill(os.getpid(), signal.SIGKILL)
            raise InjectedFault(f"{FAULT_ENV}: injected failure after epoch {epoch} of {self.run_dir.name}")
        return not (checkpoint and self.stop_at_checkpoint)


def save_model(model: Any, path: Path) -> None:
    """``model.save()`` to ``path`` atomically (through memory, so no half-written zip is ever visible)."""
    buffer = io.BytesIO()
    model.save(buffer)
    with atomic_path(path) as tmp:
        tmp.write_bytes(buffer.getvalue())


# --- one run -----------------------------------------------------------------------------


def run_one(
    spec: RunSpec,
    run_dir: str | os.PathLike,
    progress: bool = False,
    verbose: int = 0,
    callbacks: Sequence[Any] = (),
    on_checkpoint: Callable[[dict[str, Any]], None] | None = None,
) -> RunResult:
    """Train one run into ``run_dir``: skip it if finished, resume it if started, else start it.

    :param spec: the run
    :param run_dir: its folder (``DIR/EXPERIMENT/RUN_ID`` in a grid)
    :param progress: show a progress bar in traces
    :param verbose: the model's verbosity (1: SB3's log table every epoch)
    :param callbacks: extra callbacks for ``learn()`` (e.g. SB3 or FedCallbacks of a notebook)
    :param on_checkpoint: called with the epoch's metrics row after each checkpoint
        (see :class:`RunRecorder`; the Ray backend reports it to Tune)
    :return: what was done
    :raises ResultsMismatchError: if the folder holds another config's results
    """
    run_dir = Path(run_dir)
    check_run_dir(run_dir, spec)
    if (run_dir / DONE_FILE).exists():
        return _result_from_done(spec, run_dir, "skipped")

    federation = make_run_federation(spec)
    model, rows, wall_offset, status = _resume_or_start(spec, run_dir, federation, verbose)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(
            total=spec.total_traces, initial=model.num_traces, unit="traces", desc=spec.run_id, leave=False
        )
    n_nodes = federation.n_nodes
    # Local learners restart their episodes at every learn() call, so their runs train in one
    # learn() per checkpoint interval: a resumed run then makes the very calls an uninterrupted one does.
    chunked = spec.uses_local_learner
    recorder = RunRecorder(
        run_dir,
        n_nodes,
        spec.checkpoint_every,
        rows,
        wall_offset,
        bar,
        stop_at_checkpoint=chunked,
        on_checkpoint=on_checkpoint,
    )
    try:
        reset = status != "resumed"
        while model.num_traces < spec.total_traces:
            before = (model.num_traces, len(recorder.rows))
            model.learn(
                total_traces=spec.total_traces if reset else spec.total_traces - model.num_traces,
                callback=[recorder, *callbacks],
                reset_num_timesteps=reset,
                log_interval=1 if verbose else None,
            )
            reset = False
            if not chunked or (model.num_traces, len(recorder.rows)) == before:
                break  # done (or stopped by one of ``callbacks``)
    finally:
        if bar is not None:
            bar.close()
    write_metrics(run_dir / METRICS_FILE, recorder.rows, n_nodes)
    save_model(model, run_dir / MODEL_FILE)
    metrics = read_metrics(run_dir)
    summary = {
        "run_id": spec.run_id,
        "config_hash": spec.config_hash(),
        "epochs": len(recorder.rows),
        "traces": int(model.num_traces),
        "timesteps": int(model.num_timesteps),
        "final_total_reward": final_window_mean(metrics, "total_reward", _final_traces(spec)),
        "wall_time_s": float(recorder.rows[-1]["wall_time_s"]) if recorder.rows else 0.0,
        "resumed": status == "resumed",
    }
    _write_json(run_dir / DONE_FILE, summary)
    (run_dir / CHECKPOINT_FILE).unlink(missing_ok=True)
    return RunResult(
        spec.run_id,
        str(run_dir),
        status,
        summary["epochs"],
        summary["traces"],
        summary["final_total_reward"],
        summary["wall_time_s"],
    )


def _finished_twin(spec: RunSpec, run_dir: Path) -> Path | None:
    """A finished run of the same config hash in another folder of the same results folder."""
    results = run_dir.parent.parent
    # only experiment folders (with their manifest) of the runner's layout DIR/EXPERIMENT/RUN_ID
    if not (run_dir.parent / MANIFEST_FILE).exists():
        return None
    digest = spec.config_hash()
    for done in sorted(results.glob(f"*/*/{DONE_FILE}")):
        twin = done.parent
        if twin.resolve() == run_dir.resolve() or not (twin / METRICS_FILE).exists():
            continue
        if not (twin.parent / MANIFEST_FILE).exists():
            continue
        try:
            summary = json.loads(done.read_text())
            stored = json.loads((twin / CONFIG_FILE).read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if summary.get("config_hash") == digest and stored.get("config_hash") == digest:
            if stored.get("config_version") == CONFIG_VERSION:
                return twin
    return None


def reuse_finished_twin(spec: RunSpec, run_dir: str | os.PathLike) -> RunResult | None:
    """Copy the finished run of the same config from another experiment folder, if there is one.

    Only between experiment folders of one results folder (``DIR/EXPERIMENT/RUN_ID``, each with
    its ``experiment.json``): :func:`run_specs` and the Ray backend call it before they start a run.
    Several experiments of the paper share runs: FedPG-AP with (2.5, 3.0) and e0 = 1 is a group
    of ``training_comparison``, ``thresholds`` and ``initial_partition``. Their config hashes
    (everything that changes the numbers) are equal, so the run is trained once per results
    folder: ``metrics.csv`` and ``model.zip`` are copied, and ``DONE`` (written last) names the
    source in ``reused_from``. A run with its own ``DONE`` or checkpoint is left alone.

    :param spec: the run
    :param run_dir: its folder (``config.json`` already checked)
    :return: the ``"reused"`` result, or None if no finished twin exists
    """
    run_dir = Path(run_dir)
    if (run_dir / DONE_FILE).exists() or (run_dir / CHECKPOINT_FILE).exists():
        return None
    twin = _finished_twin(spec, run_dir)
    if twin is None:
        return None
    run_dir.mkdir(parents=True, exist_ok=True)
    for name in (METRICS_FILE, MODEL_FILE):
        if (twin / name).exists():
            with atomic_path(run_dir / name) as tmp:
                shutil.copyfile(twin / name, tmp)
    summary = json.loads((twin / DONE_FILE).read_text())
    summary.update(run_id=spec.run_id, reused_from=f"{twin.parent.name}/{twin.name}")
    _write_json(run_dir / DONE_FILE, summary)
    return _result_from_done(spec, run_dir, "reused")


def _final_traces(spec: RunSpec) -> int:
    return round(spec.total_traces * PAPER_FINAL_TRACES / PAPER_TRACES)


def _resume_or_start(
    spec: RunSpec, run_dir: Path, federation: Any, verbose: int
) -> tuple[Any, list[dict[str, Any]], float, str]:
    """The model to train and the metrics rows before it: from the checkpoint, or new."""
    checkpoint = run_dir / CHECKPOINT_FILE
    if checkpoint.exists():
        model = model_class(spec.method).load(checkpoint, env=federation, device="cpu", verbose=verbose)
        epoch = int(model._n_epochs)
        stored = read_metrics_rows(run_dir / METRICS_FILE) if (run_dir / METRICS_FILE).exists() else []
        rows: list[dict[str, Any]] = [
            {key: _parse(value) for key, value in row.items()} for row in stored if int(row["epoch"]) <= epoch
        ]
        if [int(row["epoch"]) for row in rows] == list(range(1, epoch + 1)):
            wall = float(rows[-1]["wall_time_s"]) if rows else 0.0
            return model, rows, wall, "resumed"
        warnings.warn(
            f"{run_dir}: metrics.csv does not cover the checkpoint's {epoch} epochs; restarting the run",
            RuntimeWarning,
            stacklevel=2,
        )
    return build_model(spec, federation, verbose), [], 0.0, "trained"


def _parse(text: str) -> Any:
    """A stored cell back to its value: '' -> None, ints as int, floats exactly (repr round trip)."""
    if text == "":
        return None
    try:
        return int(text)
    except ValueError:
        return float(text)


def _result_from_done(spec: RunSpec, run_dir: Path, status: str) -> RunResult:
    done = json.loads((run_dir / DONE_FILE).read_text())
    return RunResult(
        spec.run_id,
        str(run_dir),
        status,
        int(done.get("epochs", 0)),
        int(done.get("traces", 0)),
        float(done.get("final_total_reward", float("nan"))),
        float(done.get("wall_time_s", 0.0)),
    )


# --- experiments ---------------------------------------------------------------------------


def experiment_dir(
    results: str | os.PathLike, experiment: str | Experiment, threshold_mode: str | None = None
) -> Path:
    """``DIR/EXPERIMENT`` (``EXPERIMENT-relative`` for relative thresholds).

    :param results: the results folder (``--out``)
    :param experiment: one of :data:`~sb3_fed.experiments.grid.EXPERIMENTS`
    :param threshold_mode: ``"absolute"``, ``"relative"`` or None (the experiment's own)
    """
    return Path(results) / get_experiment(experiment).folder(threshold_mode)


def _init_worker() -> None:
    import torch

    torch.set_num_threads(1)
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(name, "1")
    warnings.filterwarnings("ignore", category=UserWarning)


def _run_task(spec_dict: dict[str, Any], run_dir: str) -> RunResult:
    """One run in a worker process (picklable arguments; errors come back as a failed result)."""
    spec = RunSpec.from_dict(spec_dict)
    try:
        return run_one(spec, run_dir)
    except (ResultsMismatchError, LocalLearnerUnavailable) as error:
        return RunResult(spec.run_id, run_dir, "failed", error=f"{type(error).__name__}: {error}")
    except Exception as error:  # reported in the parent with the traceback's last lines
        tail = "".join(traceback.format_exception(error)[-3:]).strip()
        return RunResult(spec.run_id, run_dir, "failed", error=f"{type(error).__name__}: {error}\n{tail}")


def check_specs(specs: Sequence[RunSpec], exp_dir: Path) -> None:
    """Refuse a set of runs before any work starts: duplicate run ids, methods this FedPG lacks,
    run folders of another config (``config.json`` is written in new ones).

    :param specs: the runs
    :param exp_dir: the experiment folder
    :raises ValueError: on duplicate run ids
    :raises LocalLearnerUnavailable: if a method needs ``FedPG(local_learner=...)``
    :raises ResultsMismatchError: if a run folder holds another config's results
    """
    ids = [spec.run_id for spec in specs]
    if len(set(ids)) != len(ids):
        raise ValueError(f"run ids must be unique within an experiment, got {ids}")
    needs_learner = sorted({s.method for s in specs if "local_learner" in METHODS[s.method][1]})
    if needs_learner and not local_learner_available():
        raise LocalLearnerUnavailable(
            f"methods {needs_learner} need FedPG(local_learner=...), which this version of sb3_fed does not have yet"
        )
    for spec in specs:
        check_run_dir(exp_dir / spec.run_id, spec)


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
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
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
                done(_result_from_done(spec, run_dir, "skipped"))
            elif (reused := reuse_finished_twin(spec, run_dir)) is not None:
                done(reused)
            else:
                todo.append(spec)
        if workers == 1 or len(todo) <= 1:
            for spec in todo:
                done(_run_inline(spec, exp_dir / spec.run_id, progress))
        elif todo:
            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(
                min(workers, len(todo)), mp_context=context, initializer=_init_worker
            ) as pool:
                futures = {
                    pool.submit(_run_task, spec.to_dict(), str(exp_dir / spec.run_id)): spec for spec in todo
                }
                for future in as_completed(futures):
                    spec = futures[future]
                    try:
                        done(future.result())
                    except Exception as error:  # the worker process died (killed, out of memory)
                        done(RunResult(spec.run_id, str(exp_dir / spec.run_id), "failed", error=repr(error)))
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
    except (ResultsMismatchError, LocalLearnerUnavailable) as error:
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
    from tqdm.auto import tqdm

    return tqdm(total=total, unit="run", desc=name, file=sys.stderr)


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
    :param backend: ``"local"`` (this process, or ``workers`` processes) or ``"ray"`` (one Ray Tune
        trial per run, :func:`~sb3_fed.distributed.ray_tune.run_specs_ray`; the validation and
        the system model stay in this process)
    :param address: with ``backend="ray"``: the Ray cluster to join (``"auto"``), None for a local Ray
    :return: the runs' results (empty for ``system_model``)
    :raises ResultsMismatchError: if ``out`` holds results of another config
    :raises RunFailedError: if runs failed (the others are done)
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; valid backends: {', '.join(BACKENDS)}")
    experiment = get_experiment(experiment)
    threshold_mode = experiment.mode(threshold_mode)
    budget = get_budget(budget)
    exp_dir = experiment_dir(out, experiment, threshold_mode)
    if experiment.kind == "system":
        from sb3_fed.experiments.validation import run_system_model

        check_manifest(exp_dir, experiment.manifest(budget, threshold_mode))
        run_system_model(exp_dir, budget, progress=progress)
        return []
    if experiment.kind == "validation":
        from sb3_fed.experiments.validation import run_validation

        assert experiment.source is not None
        results = run_experiment(
            experiment.source, budget, seeds, out, workers, threshold_mode, progress, backend, address
        )
        check_manifest(exp_dir, experiment.manifest(budget, threshold_mode))
        run_validation(out, budget, threshold_mode, progress=progress)
        return results
    check_manifest(exp_dir, experiment.manifest(budget, threshold_mode))
    specs = experiment.runs(budget, seeds, threshold_mode)
    if backend == "ray":  # imported here: the local runner never imports Ray
        from sb3_fed.distributed.ray_tune import run_specs_ray

        return run_specs_ray(specs, exp_dir, address=address, progress=progress)
    return run_specs(specs, exp_dir, workers, progress)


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
) -> dict[str, list[RunResult]]:
    """Every experiment (the whole grid); one failing experiment does not stop the others.

    ``local_learners`` is left out (with a warning) while ``FedPG(local_learner=...)`` is missing.
    ``backend`` and ``address`` are :func:`run_experiment`'s; with ``backend="ray"`` every
    experiment connects to Ray anew unless Ray is initialised already (the CLI keeps one
    :func:`~sb3_fed.distributed.ray_tune.ray_session` open for all of them).

    :raises RunFailedError: at the end, listing the experiments that failed
    """
    from sb3_fed.experiments.grid import EXPERIMENTS

    names = list(EXPERIMENTS) if experiments is None else list(experiments)
    done: dict[str, list[RunResult]] = {}
    errors = []
    for name in names:
        if name == "local_learners" and experiments is None and not local_learner_available():
            warnings.warn(
                "local_learners skipped: FedPG(local_learner=...) is not available in this version",
                UserWarning,
                stacklevel=2,
            )
            continue
        try:
            done[name] = run_experiment(
                name, budget, seeds, out, workers, threshold_mode, progress, backend, address
            )
        except (RunFailedError, ResultsMismatchError) as error:
            errors.append(f"{name}: {error}")
    if errors:
        raise RunFailedError("\n".join(errors))
    return done


@dataclass
class RunData:
    """
    One stored run, as the figures read it.

    :param run_id: folder name
    :param spec: its :class:`RunSpec`
    :param metrics: :func:`read_metrics` columns
    :param done: whether it finished
    """

    run_id: str
    spec: RunSpec
    metrics: dict[str, np.ndarray]
    done: bool = True
    run_dir: Path = field(default_factory=Path)


def load_manifest(
    results: str | os.PathLike, experiment: str, threshold_mode: str | None = None
) -> dict[str, Any]:
    """The stored ``experiment.json`` of an experiment; a clear error if it was never run.

    :param results: the results folder
    :param experiment: its name
    :param threshold_mode: ``"absolute"``, ``"relative"`` or None (the experiment's own)
    """
    threshold_mode = get_experiment(experiment).mode(threshold_mode)
    exp_dir = experiment_dir(results, experiment, threshold_mode)
    path = exp_dir / MANIFEST_FILE
    if not path.exists():
        mode = " --threshold-mode relative" if threshold_mode == "relative" else ""
        raise FileNotFoundError(
            f"no results of experiment {experiment!r} in {results} ({path} is missing); "
            f"run `sagin-fed run {experiment} --out {results}{mode}` first"
        )
    manifest = json.loads(path.read_text())
    if manifest.get("config_version") != CONFIG_VERSION:
        raise ResultsMismatchError(
            f"{exp_dir} was written by config version {manifest.get('config_version')!r}, this is version "
            f"{CONFIG_VERSION}: rerun the experiment into another folder"
        )
    return manifest


def load_runs(
    results: str | os.PathLike, experiment: str, threshold_mode: str | None = None, finished_only: bool = True
) -> dict[str, list[RunData]]:
    """The stored runs of an experiment by group (manifest order), seeds in order.

    :param results: the results folder
    :param experiment: a training experiment's name
    :param threshold_mode: ``"absolute"``, ``"relative"`` or None (the experiment's own)
    :param finished_only: only runs with ``DONE``
    """
    manifest = load_manifest(results, experiment, threshold_mode)
    exp_dir = experiment_dir(results, experiment, threshold_mode)
    by_group: dict[str, list[RunData]] = {g["group"]: [] for g in manifest["groups"]}
    for run_dir in sorted(p for p in exp_dir.iterdir() if (p / CONFIG_FILE).exists()):
        done = (run_dir / DONE_FILE).exists()
        if (finished_only and not done) or not (run_dir / METRICS_FILE).exists():
            continue
        spec = read_run_config(run_dir)
        if spec.group in by_group:
            by_group[spec.group].append(RunData(run_dir.name, spec, read_metrics(run_dir), done, run_dir))
    for runs in by_group.values():
        runs.sort(key=lambda r: r.spec.seed)
    return by_group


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
    "InjectedFault",
    "LocalLearnerUnavailable",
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
    "final_window_mean",
    "load_manifest",
    "load_model",
    "load_runs",
    "make_run_federation",
    "metric_columns",
    "metrics_row",
    "missing_model_hint",
    "model_class",
    "read_metrics",
    "read_run_config",
    "reuse_finished_twin",
    "run_all",
    "run_experiment",
    "run_one",
    "run_specs",
    "run_status",
    "write_metrics",
]
