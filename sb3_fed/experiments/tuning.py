"""The hyperparameter study (``sagin-fed tune``, docs/tuning.md): Optuna TPE, pruned on whole seeds.

One *study* tunes one method with one head and one credit (:class:`StudyConfig`): each trial
samples the settings the paper leaves open (:func:`sample_params`), trains the method on every
tuning seed in turn (federation and training seed ``s`` for ``s`` in :data:`TUNING_SEEDS`), and
is scored by the deterministic policy's validated rate (:func:`objective_value`):

- every ``eval_every`` traces, each node's policy plays ``eval_runs`` fresh environments of its
  hotspot (:func:`sb3_fed.evaluation.validate_federation`, seed :data:`TUNING_VALIDATION_SEED`);
  the mean rate (kbps) is stored (``tune_validation.csv``) and reported to Optuna at step
  ``seed index x points + point`` (the trial's learning curve, shown by any Optuna dashboard);
- at the end of each seed's run the final model is validated on ``final_eval_runs``
  environments per node; the trial's value is the mean over its seeds. After each seed but the
  last, :class:`~sb3_fed.experiments.pruning.ShareOfBestPruner` judges the trial on the final
  rates of the seeds it has finished (user attribute ``seed_rates``): the periodic validations
  do not predict a run's end, so they never prune.

Why this objective: what the paper reports and what our acceptance asks (Fig. 13) is the
validated rate of the trained deterministic policy on fresh environments, and the sampled
training reward does not show what the sigmoid head learns (it keeps the sampled policy near
uniform while its argmax learns). Seeds of the evaluation grid (below 100) are refused.

Storage: an Optuna study in SQLite (default ``OUT/STUDY/study.db``), named ``STUDY``, so running
the same command again resumes it: finished trials are kept, a trial left RUNNING by a killed
process is marked FAIL and enqueued again with the same settings, continuing its run folders
from their checkpoints. Every trial's runs are ordinary run folders
(``OUT/STUDY/trialNNNN_seedS/``: ``config.json``, ``metrics.csv``, ``DONE``, ...), plus
``tune_validation.csv`` (the periodic validations) and ``tune_final.json`` (the final one).
At the end the best trial's settings are written as a hyperparameter file
(``OUT/STUDY/best.yml``, merged into ``--into``) that ``--hparams PATH`` reads.

``backend="ray"`` runs the same trials on Ray Tune (:func:`run_study_ray`): Tune's
``OptunaSearch`` (TPE) and the ``ASHAScheduler`` on the same whole-seed steps.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import json
import math
import multiprocessing
import os
import time
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sagin_envs.config import FLIGHT_MODELS, HANDOVERS, LOS_MODELS, OBSERVATIONS, SystemConfig
from sagin_envs.files import atomic_path
from sb3_fed.common.checks import check_choice, check_float, check_int, check_positive_int
from sb3_fed.common.constants import PAPER_THRESHOLDS
from sb3_fed.experiments import hparams as hp
from sb3_fed.experiments.grid import (
    CREDITS,
    METHODS,
    PHASE_LOGITS,
    PHASE_VECTORS,
    RELATIVE_THRESHOLDS,
    RunSpec,
    get_budget,
)

#: the tuning federations and training seeds (the evaluation grid uses seeds 0-4, more from 5)
TUNING_SEEDS = (100, 101, 102)
#: seeds below this are the evaluation grid's and refused
FIRST_TUNING_SEED = 100
#: seed of the tuning validations' environments (not the grid's validation seed)
TUNING_VALIDATION_SEED = 3_000_017
VALIDATION_FILE = "tune_validation.csv"
#: the run's final validation (``final_eval_runs`` environments per node), the trial's value per seed
FINAL_VALIDATION_FILE = "tune_final.json"
STUDY_FILE = "study.json"
#: user attribute of a trial: its final rates (kbps) of the seeds it has finished, in seed order
SEED_RATES_ATTR = "seed_rates"
BEST_FILE = "best.yml"


def _is_learner(method: str) -> bool:
    return "local_learner" in METHODS[method][1]


@dataclass(frozen=True)
class StudyConfig:
    """
    One study: a method, its head and credit, the budget, the seeds and the pruning schedule.

    :param method: one of :data:`~sb3_fed.experiments.grid.METHODS`
    :param budget: the budget of every trial's runs (``paper`` for the study; ``test`` in tests)
    :param head: ``"sigmoid"`` or ``"linear"`` (native methods; None for the local learners)
    :param credit: ``"joint"``, ``"factored"`` or ``"factored-slot"`` (native methods; None for the
        local learners)
    :param flight: the env's flight action, ``"polar"`` (the paper's) or ``"cartesian"`` (beyond the
        paper, ``SystemConfig(flight=...)``); every method
    :param observation: what the env's state holds, ``"paper"`` or ``"relative"`` (beyond the
        paper, ``SystemConfig(observation=...)``); every method
    :param offset_scale: with ``observation="relative"``, the length in metres the users' offsets
        are read on (``SystemConfig(offset_scale=...)``, beyond the paper); None (default): the
        hotspot's half-widths. A fixed setting of the study, not searched; every method
    :param los: the env's line of sight, ``"ones"`` (the paper's) or ``"upa"`` (planar-array steering
        vectors, beyond the paper, ``SystemConfig(los=...)``); every method
    :param handover: the satellite handover, ``"paper"`` or ``"elevation"`` (the highest satellite,
        ``SystemConfig(handover=...)``); every method
    :param phase_logits: ``"state"`` (the paper's network), ``"constant"`` (one learned phase
        vector, ``FedPolicy(phase_logits=...)``) or ``"tied"`` (that vector as a row shared by the
        elements plus their offsets); with a vector its step-size multiple ``phase_lr_scale`` is
        searched; every method (the local learners' policy has the same option)
    :param lr_floor: every trial's step sizes decay linearly to ``lr_floor`` times their start over
        the run (:attr:`~sb3_fed.experiments.grid.RunSpec.lr_floor`), in (0, 1]; 1 (default):
        constant. A fixed setting of the study, not searched; native methods only
    :param element_lr_scale: with ``phase_logits="tied"``, every trial's element offsets step at
        this multiple of the phase step (:attr:`~sb3_fed.experiments.grid.RunSpec.element_lr_scale`,
        beyond the paper), in (0, 1]; 1 (default): the phase step. A fixed setting of the study,
        not searched
    :param seeds: tuning seeds (federation and training seed), all >= :data:`FIRST_TUNING_SEED`
    :param n_trials: trials to finish (complete or pruned), the same for every method
    :param eval_every: traces between periodic validations (default: a sixth of the budget)
    :param eval_runs: fresh environments per node in a periodic validation (>= 2)
    :param final_eval_runs: fresh environments per node in a run's final validation (>= 2)
    :param n_startup_trials: complete trials before the pruner prunes
    :param prune_share: a trial is pruned after a seed when its mean final rate is below this
        share of the best finished trial's over the same seeds
        (:class:`~sb3_fed.experiments.pruning.ShareOfBestPruner`), in (0, 1]
    :param sampler_seed: seed of the TPE sampler
    """

    method: str
    budget: str = "paper"
    head: str | None = "sigmoid"
    credit: str | None = "joint"
    flight: str = "polar"
    observation: str = "paper"
    offset_scale: float | None = None
    los: str = "ones"
    handover: str = "paper"
    phase_logits: str = "state"
    lr_floor: float = 1.0
    element_lr_scale: float = 1.0
    seeds: tuple[int, ...] = TUNING_SEEDS
    n_trials: int = 16
    eval_every: int | None = None
    eval_runs: int = 4
    final_eval_runs: int = 10
    n_startup_trials: int = 4
    prune_share: float = 0.5
    sampler_seed: int = 0

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        check_choice("method", self.method, METHODS, "methods")
        budget = get_budget(self.budget)
        check_choice("flight", self.flight, FLIGHT_MODELS, "flight forms")
        check_choice("observation", self.observation, OBSERVATIONS, "observations")
        if self.offset_scale is not None:
            key = hp.KEYS["offset_scale"]  # the range a hyperparameter file allows
            scale = check_float("offset_scale", self.offset_scale, key.low, key.high, low_open=key.low_open)
            SystemConfig(observation=self.observation, offset_scale=scale)  # the env's rule: relative only
            set_(self, "offset_scale", scale)
        check_choice("los", self.los, LOS_MODELS, "line-of-sight models")
        check_choice("handover", self.handover, HANDOVERS, "handover rules")
        check_choice("phase_logits", self.phase_logits, PHASE_LOGITS, "sources")
        set_(self, "lr_floor", check_float("lr_floor", self.lr_floor, 0.0, 1.0, low_open=True))
        # the runs' own rule (the range, tied logits only), as a native run checks it; the local
        # learners refuse element_lr_scale below (their policy has no separate offsets' step)
        spec = RunSpec.from_budget(
            "fedpg-ap", self.budget, phase_logits=self.phase_logits, element_lr_scale=self.element_lr_scale
        )
        set_(self, "element_lr_scale", spec.element_lr_scale)
        if _is_learner(self.method):
            if (
                self.head not in (None, "sigmoid")
                or self.credit not in (None, "joint")
                or self.element_lr_scale != 1.0
                or self.lr_floor != 1.0
            ):
                raise ValueError(
                    f"head, credit, element_lr_scale and lr_floor apply to the native methods only, not "
                    f"{self.method!r} (got head={self.head!r}, credit={self.credit!r}, "
                    f"element_lr_scale={self.element_lr_scale!r}, lr_floor={self.lr_floor!r})"
                )
            set_(self, "head", None)
            set_(self, "credit", None)
        else:
            check_choice("head", self.head, hp.HEADS, "heads")
            check_choice("credit", self.credit, CREDITS, "credits")
        seeds = tuple(check_int("seed", s, low=0) for s in self.seeds)
        evaluation = [s for s in seeds if s < FIRST_TUNING_SEED]
        if evaluation:
            raise ValueError(
                f"seeds {evaluation} belong to the evaluation grid (seeds 0-{FIRST_TUNING_SEED - 1}; the reported "
                f"grid uses 0-4): tune on seeds >= {FIRST_TUNING_SEED} only, e.g. 100 101 102, so the settings "
                "are never chosen on the seeds we report"
            )
        if not seeds or len(set(seeds)) != len(seeds):
            raise ValueError(f"seeds must be distinct, got {list(self.seeds)!r}")
        set_(self, "seeds", seeds)
        set_(self, "n_trials", check_positive_int("n_trials", self.n_trials))
        every = self.eval_every if self.eval_every is not None else max(1, budget.total_traces // 6)
        set_(self, "eval_every", check_int("eval_every", every, low=1, high=budget.total_traces))
        set_(self, "eval_runs", check_int("eval_runs", self.eval_runs, low=2))
        set_(self, "final_eval_runs", check_int("final_eval_runs", self.final_eval_runs, low=2))
        set_(self, "n_startup_trials", check_int("n_startup_trials", self.n_startup_trials, low=0))
        set_(self, "prune_share", check_float("prune_share", self.prune_share, 0.0, 1.0, low_open=True))

    @property
    def name(self) -> str:
        """The study's name and folder:
        ``METHOD[-HEAD-CREDIT][-cartesian|-waypoint][-relative[-offsetL]][-upa][-elevation][-constant|-tied[-elementK]][-floorF]-BUDGET``."""
        parts = [self.method] + ([self.head, self.credit] if self.head else [])
        parts += [self.flight] * (self.flight != "polar") + ["relative"] * (self.observation == "relative")
        parts += [f"offset{self.offset_scale:g}"] if self.offset_scale is not None else []
        parts += self._scene_parts()
        parts += [self.phase_logits] * (self.phase_logits != "state")
        parts += [f"element{self.element_lr_scale:g}"] * (self.element_lr_scale != 1.0)
        parts += [f"floor{self.lr_floor:g}"] * (self.lr_floor != 1.0)
        return "-".join(str(p) for p in [*parts, get_budget(self.budget).name])

    @property
    def merge_file(self) -> str:
        """The default hyperparameter file the best settings are merged into:
        ``tuned-HEAD-CREDIT[-upa][-elevation].yml`` (``tuned-local...`` for the local learners).

        The file is keyed by method, so a later study of a method replaces its entry. A study of
        another scene (``los``, ``handover``) has another optimum: it gets a file of its own
        instead of replacing the paper scene's entry.
        """
        parts = ["tuned", *([self.head, self.credit] if self.head else ["local"]), *self._scene_parts()]
        return "-".join(parts) + ".yml"

    def _scene_parts(self) -> list[str]:
        """The scene's parts of :attr:`name` and :attr:`merge_file`: ``los`` and ``handover``
        where they leave the paper's."""
        return [self.los] * (self.los != "ones") + [self.handover] * (self.handover != "paper")

    @property
    def points(self) -> int:
        """Periodic validations per run (Optuna's reporting steps per seed)."""
        return get_budget(self.budget).total_traces // self.eval_every

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["seeds"] = list(self.seeds)
        return out


# --- the search space ------------------------------------------------------------------------


#: the native methods' search space (:func:`sample_params`): log-uniform ranges, then choices;
#: :func:`baseline_params` checks the shipped settings against the same values
_STEP_SIZE = (1e-4, 5e-2)
_IW_CLIP = (1.5, 100.0)
_ADAM_EPS = (1e-8, 1e-3)
_HEAD_GAIN = (1e-3, 1.0)
_PHASE_LR_SCALE = (10.0, 3000.0)
_GAMMAS = (0.9, 0.95, 0.98, 0.99, 0.995, 1.0)
_BETA1S = (0.0, 0.5, 0.9)
_BETA2S = (0.99, 0.999, 0.9999)


def sample_params(trial: Any, config: StudyConfig) -> dict[str, Any]:
    """Sample a trial's settings: only what the paper leaves open (docs/tuning.md).

    Native methods: the master's step size, the nodes' (tied or separate; FedPG methods), gamma,
    the importance-weight truncation, Adam's beta1, beta2 and eps, the head's initial gain, and
    with a phase vector (``phase_logits="constant"`` or ``"tied"``) its step-size multiple.
    Local learners (PPO / A2C): their step size, gamma, entropy coefficient, GAE lambda, (PPO)
    clip range and with a phase vector its step-size multiple. The names are the hyperparameter file's keys (:data:`~sb3_fed.experiments.hparams.KEYS`),
    except ``lr_mode`` and ``iw_clip_off``.

    :param trial: an Optuna trial (``suggest_*``)
    :param config: the study
    :return: the suggested values (``trial.params``)
    """
    if _is_learner(config.method):
        trial.suggest_float("learning_rate", 1e-5, 1e-2, log=True)
        trial.suggest_categorical("gamma", [0.9, 0.95, 0.98, 0.99, 0.995, 1.0])
        trial.suggest_float("ent_coef", 1e-8, 0.1, log=True)
        trial.suggest_categorical("gae_lambda", [0.9, 0.95, 0.98, 1.0])
        if METHODS[config.method][1]["local_learner"] == "PPO":
            trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3])
        if config.phase_logits in PHASE_VECTORS:
            trial.suggest_float("phase_lr_scale", *_PHASE_LR_SCALE, log=True)
        return dict(trial.params)
    trial.suggest_float("learning_rate", *_STEP_SIZE, log=True)
    if config.method != "svrpg":  # SVRPG's nodes have one step size
        if trial.suggest_categorical("lr_mode", ["tied", "separate"]) == "separate":
            trial.suggest_float("local_learning_rate", *_STEP_SIZE, log=True)
    trial.suggest_categorical("gamma", list(_GAMMAS))
    if not trial.suggest_categorical("iw_clip_off", [False, True]):
        trial.suggest_float("iw_clip", *_IW_CLIP, log=True)
    trial.suggest_categorical("adam_beta1", list(_BETA1S))
    trial.suggest_categorical("adam_beta2", list(_BETA2S))
    trial.suggest_float("adam_eps", *_ADAM_EPS, log=True)
    trial.suggest_float("head_gain", *_HEAD_GAIN, log=True)
    if config.phase_logits in PHASE_VECTORS:
        trial.suggest_float("phase_lr_scale", *_PHASE_LR_SCALE, log=True)
    return dict(trial.params)


def baseline_params(
    config: StudyConfig, baseline: str | os.PathLike | None = None
) -> tuple[str, dict[str, Any]] | None:
    """The settings a new study tries first: those a user gets today, as the study's params.

    The shipped file ``--hparams`` defaults to for the study's credit (``tuned`` or
    ``tuned-factored``), else ``untuned`` (the stored grid's settings), whichever has an entry
    for the method at the budget with the study's head, credit, flight, observation and phase
    logits. So the
    study answers whether anything beats the shipped defaults on the tuning seeds. ``baseline``,
    a hyperparameter file (``sagin-fed tune --baseline PATH``), is tried before them: e.g. the
    best settings of an earlier study on the same tuning seeds. None for the local learners, or
    when a value lies outside the search space.

    :param config: the study
    :param baseline: a hyperparameter file to look in first, or None
    :return: (the file's name, the params), or None
    :raises ValueError: if ``baseline`` has no entry for the study (method, budget, head, credit,
        flight, observation and phase logits) or one outside the search space
    """
    if _is_learner(config.method):
        return None
    names = [baseline] if baseline is not None else []
    for name in [*names, *dict.fromkeys((hp.default_name(config.credit), "untuned"))]:
        entry = hp.load(name).get(hp.env_key(config.budget), {}).get(config.method)
        if entry is None:
            continue
        spec = RunSpec.from_budget(
            config.method, config.budget, **hp.spec_settings(entry, config.method, config.budget)
        )
        head = next(key for key, value in hp.HEADS.items() if value == spec.output_activation)
        env = tuple(spec.env_kwargs.get(key, _LATER_STUDY_FIELDS[key]) for key in hp.ENV_KEYS)
        study_env = tuple(getattr(config, key) for key in hp.ENV_KEYS)
        if (head, spec.credit, *env, spec.phase_logits, spec.element_lr_scale, spec.lr_floor) != (
            config.head,
            config.credit,
            *study_env,
            config.phase_logits,
            config.element_lr_scale,
            config.lr_floor,
        ):
            continue
        params: dict[str, Any] = {"learning_rate": spec.learning_rate}
        if config.method != "svrpg":
            params["lr_mode"] = "tied" if spec.local_learning_rate is None else "separate"
            if spec.local_learning_rate is not None:
                params["local_learning_rate"] = spec.local_learning_rate
        params["gamma"] = spec.gamma
        params["iw_clip_off"] = spec.iw_clip is None
        if spec.iw_clip is not None:
            params["iw_clip"] = spec.iw_clip
        params["adam_beta1"], params["adam_beta2"] = spec.adam_betas
        params["adam_eps"] = spec.adam_eps
        params["head_gain"] = spec.head_gain
        if config.phase_logits in PHASE_VECTORS:
            params["phase_lr_scale"] = spec.phase_lr_scale
        floats = {"learning_rate": _STEP_SIZE, "local_learning_rate": _STEP_SIZE, "iw_clip": _IW_CLIP,
                  "adam_eps": _ADAM_EPS, "head_gain": _HEAD_GAIN, "phase_lr_scale": _PHASE_LR_SCALE}  # fmt: skip
        inside = all(low <= params[key] <= high for key, (low, high) in floats.items() if key in params)
        inside &= (
            params["gamma"] in _GAMMAS and params["adam_beta1"] in _BETA1S and params["adam_beta2"] in _BETA2S
        )
        if not inside and name == baseline:
            raise ValueError(f"baseline {baseline}: its {config.method} entry lies outside the search space")
        return (str(name), params) if inside else None
    if baseline is not None:
        raise ValueError(
            f"baseline {baseline} has no {config.method} entry at {hp.env_key(config.budget)} with the study's "
            f"head={config.head}, credit={config.credit}, flight={config.flight}, observation={config.observation}, "
            f"offset_scale={config.offset_scale}, los={config.los}, handover={config.handover}, "
            f"phase_logits={config.phase_logits}, "
            f"element_lr_scale={config.element_lr_scale}, lr_floor={config.lr_floor}"
        )
    return None


def file_settings(params: Mapping[str, Any], config: StudyConfig) -> dict[str, Any]:
    """A trial's params as a hyperparameter file entry (with the study's head and credit).

    :param params: :func:`sample_params`'s values
    :param config: the study
    """
    values = dict(params)
    if values.pop("iw_clip_off", False):
        values["iw_clip"] = None
    values.pop("lr_mode", None)
    if config.head is not None:
        values = {"head": config.head, "credit": config.credit, **values}
    if config.phase_logits != "state":
        values["phase_logits"] = config.phase_logits
    if config.element_lr_scale != 1.0:
        values["element_lr_scale"] = config.element_lr_scale
    if config.lr_floor != 1.0:
        values["lr_floor"] = config.lr_floor
    for key in hp.ENV_KEYS:  # the env's options where the study leaves the paper's
        if getattr(config, key) != _LATER_STUDY_FIELDS[key]:
            values[key] = getattr(config, key)
    return hp.check_settings("<trial>", hp.env_key(config.budget), config.method, values)


def trial_spec(config: StudyConfig, params: Mapping[str, Any], group: str, seed: int) -> RunSpec:
    """The run of a trial on one tuning seed.

    :param config: the study
    :param params: the trial's values
    :param group: its run folders' group (``trialNNNN``)
    :param seed: the tuning seed (federation and training)
    """
    fields = hp.spec_settings(file_settings(params, config), config.method, config.budget)
    # the grid's thresholds: relative for the local learners (pseudo-gradients have their own
    # scale, as in the local_learners experiment), the paper's absolute pair for the others
    mode = "relative" if _is_learner(config.method) else "absolute"
    return RunSpec.from_budget(
        config.method,
        config.budget,
        **fields,
        seed=seed,
        federation_seed=seed,
        threshold_mode=mode,
        thresholds=RELATIVE_THRESHOLDS[PAPER_THRESHOLDS] if mode == "relative" else PAPER_THRESHOLDS,
        experiment=config.name,
        group=group,
        label=f"{config.name} {group}",
    )


# --- validation during training --------------------------------------------------------------


def _validated_rate(model: Any, federation: Any, n_runs: int) -> tuple[float, list[float]]:
    from sb3_fed.evaluation import model_policy, validate_federation

    results = validate_federation(
        lambda n: model_policy(model, node=n, deterministic=True), federation, n_runs, TUNING_VALIDATION_SEED
    )
    nodes = [results[f"node_{n}"].mean_rate for n in range(federation.n_nodes)]
    return results["all"].mean_rate, nodes


def _read_rows(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def _write_rows(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def make_validation_callback(
    spec: RunSpec,
    run_dir: Path,
    config: StudyConfig,
    report: Callable[[float, int], None],
    step_offset: int,
) -> Any:
    """A callback validating the model every ``eval_every`` traces and reporting each rate.

    Rows go to ``run_dir/tune_validation.csv``; a resumed run reports the stored rows up to its
    checkpoint again (a trial retried after a kill gets them too) and goes on from there.

    :param spec: the run
    :param run_dir: its folder
    :param config: the study
    :param report: ``(rate_kbps, step) -> None``; may raise to stop the trial (pruning)
    :param step_offset: the step of this seed's first point (seed index x points)
    """
    from sb3_fed.callbacks import EpochData, FedCallback
    from sb3_fed.experiments.models import make_run_federation

    path = run_dir / VALIDATION_FILE

    class TuneValidation(FedCallback):
        def __init__(self) -> None:
            super().__init__()
            self.federation = make_run_federation(spec)
            self.rows: list[dict[str, Any]] | None = None

        def _start(self, up_to: float | None = None) -> None:
            """Report the stored validations up to ``up_to`` traces (default: the model's)."""
            traces = int(self.model.num_traces) if up_to is None else up_to
            self.rows = [row for row in _read_rows(path) if int(row["traces"]) <= traces]
            for row in self.rows:
                report(float(row["rate_kbps"]), int(row["step"]))

        def _on_epoch_end(self, data: EpochData) -> bool:
            if self.rows is None:
                self._start()
            assert self.rows is not None
            point = data.num_traces // config.eval_every
            if point < 1 or point > config.points or any(int(r["point"]) == point for r in self.rows):
                return True
            rate, nodes = _validated_rate(self.model, self.federation, config.eval_runs)
            step = step_offset + point - 1
            self.rows.append(
                {
                    "point": point,
                    "step": step,
                    "epoch": data.epoch,
                    "traces": data.num_traces,
                    "rate_kbps": rate,
                }
                | {f"rate_kbps_node_{n}": value for n, value in enumerate(nodes)}
            )
            _write_rows(path, self.rows)
            report(rate, step)
            return True

        def _on_step(self) -> bool:
            return True

        def replay(self) -> None:
            """Report the stored validations of a run that was already finished (it trained no more)."""
            if self.rows is None:
                self._start(up_to=math.inf)

    return TuneValidation()


def run_trial(
    config: StudyConfig,
    params: Mapping[str, Any],
    group: str,
    study_dir: Path,
    report: Callable[[float, int], None],
    judge: Callable[[list[float]], None] | None = None,
) -> float:
    """Train a trial's runs (one per tuning seed, in order) and return its objective.

    :param config: the study
    :param params: the trial's values
    :param group: its run folders' group
    :param study_dir: ``OUT/STUDY``
    :param report: periodic ``(rate_kbps, step)`` reports
    :param judge: called after each seed with the final rates so far (kbps, seed order); may
        raise to stop the trial (pruning)
    :return: the mean over seeds of the final validated rate (kbps)
    """
    from sb3_fed.experiments.training import run_one

    finals = []
    for index, seed in enumerate(config.seeds):
        spec = trial_spec(config, params, group, seed)
        run_dir = study_dir / spec.run_id
        callback = make_validation_callback(spec, run_dir, config, report, index * config.points)
        run_one(spec, run_dir, callbacks=[callback])
        callback.replay()  # a retried trial's finished runs: their learning curves are reported too
        finals.append(_final_rate(spec, run_dir, config))
        if judge is not None:
            judge(list(finals))
    return objective_value(finals)


def _final_rate(spec: RunSpec, run_dir: Path, config: StudyConfig) -> float:
    """A finished run's final validation (``tune_final.json``): the stored one if it was made alike."""
    from sb3_fed.experiments.models import load_model, make_run_federation

    stored = _stored_final(run_dir, config)
    if stored is not None:
        return float(stored["rate_kbps"])
    model, _ = load_model(run_dir)
    rate, nodes = _validated_rate(model, make_run_federation(spec), config.final_eval_runs)
    record = {"rate_kbps": rate, "eval_runs": config.final_eval_runs, "seed": TUNING_VALIDATION_SEED}
    record |= {f"rate_kbps_node_{n}": value for n, value in enumerate(nodes)}
    with atomic_path(run_dir / FINAL_VALIDATION_FILE) as tmp:
        tmp.write_text(json.dumps(record, indent=2) + "\n")
    return rate


def _stored_final(run_dir: Path, config: StudyConfig) -> dict[str, Any] | None:
    """The run's stored final validation if it was made as ``config`` makes it (seed, environments)."""
    path = run_dir / FINAL_VALIDATION_FILE
    if not path.exists():
        return None
    record = json.loads(path.read_text())
    alike = record.get("seed") == TUNING_VALIDATION_SEED and record.get("eval_runs") == config.final_eval_runs
    return record if alike else None


def trial_seed_rates(trial: Any, config: StudyConfig, study_dir: Path) -> list[float]:
    """A trial's final rates (kbps) of the seeds it has finished, in seed order (what the pruner judges).

    The user attribute ``seed_rates`` where the trial has it; else (trials of a study begun before
    it was kept) its run folders' ``tune_final.json``, up to the first seed without one.

    :param trial: an Optuna trial of the study (frozen)
    :param config: the study
    :param study_dir: ``OUT/STUDY``
    """
    if SEED_RATES_ATTR in trial.user_attrs:
        return [float(rate) for rate in trial.user_attrs[SEED_RATES_ATTR]]
    group = trial.user_attrs.get("run_group")
    rates: list[float] = []
    if group is None:
        return rates
    for seed in config.seeds:
        stored = _stored_final(study_dir / f"{group}_seed{seed}", config)  # RunSpec.run_id's layout
        if stored is None:
            break
        rates.append(float(stored["rate_kbps"]))
    return rates


def objective_value(final_rates: Sequence[float]) -> float:
    """The trial's value: the mean over tuning seeds of the final deterministic validated rate (kbps).

    :param final_rates: one rate per seed
    """
    return float(np.mean(final_rates))


# --- the Optuna study (local backend) ---------------------------------------------------------


def _import_optuna() -> Any:
    try:
        import optuna
    except ImportError as error:
        raise ImportError(
            f'sagin-fed tune needs Optuna ({error}); install it with `pip install -e ".[tune]"`'
        ) from None
    return optuna


def storage_url(study_dir: Path, storage: str | None = None) -> str:
    """``storage`` or the default ``sqlite:///OUT/STUDY/study.db``."""
    return storage or f"sqlite:///{(study_dir / 'study.db').resolve()}"


def _sampler_seed(config: StudyConfig, *streams: int) -> int:
    """A TPE seed of its own for the study (its name hashed with CRC-32, stable across
    processes, unlike ``hash``) and for each of ``streams`` (worker, trials held)."""
    entropy = [config.sampler_seed, zlib.crc32(config.name.encode()), *streams]
    return int(np.random.SeedSequence(entropy).generate_state(1)[0])


def load_study(config: StudyConfig, study_dir: Path, storage: str | None = None, worker: int = 0) -> Any:
    """Create the study, or load it with the same name (resuming).

    The TPE sampler's seed is drawn from ``config.sampler_seed``, the study's name, ``worker``
    and the number of trials the study already holds: a fixed seed alone would give every
    worker, and every resumed process, the same random start-up draws, so they would train the
    same settings again; without the name, two studies of the same search space draw the same
    start-up settings at the same point, so a study whose ``--baseline`` came from another
    study's draw trains that baseline twice. ``constant_liar`` keeps parallel workers away from
    the settings still running.

    :param config: the study
    :param study_dir: the study's folder (its SQLite database by default)
    :param storage: Optuna storage URL (default ``sqlite:///STUDY_DIR/study.db``)
    :param worker: index of the process among those running the study at once
    :return: the Optuna study
    """
    optuna = _import_optuna()
    from sb3_fed.experiments.pruning import ShareOfBestPruner

    study = optuna.create_study(
        study_name=config.name,
        storage=storage_url(study_dir, storage),
        direction="maximize",
        pruner=ShareOfBestPruner(
            lambda trial: trial_seed_rates(trial, config, study_dir),
            config.prune_share,
            config.n_startup_trials,
        ),
        load_if_exists=True,
    )
    held = len(study.get_trials(deepcopy=False))
    seed = _sampler_seed(config, worker, held)
    study.sampler = optuna.samplers.TPESampler(
        seed=seed, n_startup_trials=config.n_startup_trials, constant_liar=True
    )
    return study


def recover_stale(study: Any) -> list[int]:
    """Mark the RUNNING trials of a killed process FAIL and enqueue their settings again.

    A trial killed before its settings were all drawn is only marked FAIL. The new trial keeps
    the old one's run folders (user attribute ``run_group``), so its runs continue from their
    checkpoints. Only one command may run a study at a time.

    :return: the numbers of the trials marked failed
    """
    optuna = _import_optuna()
    stale = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,))
    for trial in stale:
        study._storage.set_trial_state_values(trial._trial_id, optuna.trial.TrialState.FAIL)
        if not trial.user_attrs.get("sampled"):
            # killed between `ask` and the end of sampling: no run started, and enqueuing its
            # partial settings would fix some of them by accident; the next `ask` draws afresh
            continue
        group = trial.user_attrs.get("run_group", f"trial{trial.number:04d}")
        study.enqueue_trial(trial.params, user_attrs={"run_group": group, "retry_of": trial.number})
    return [trial.number for trial in stale]


def draw_params(trial: Any, config: StudyConfig) -> dict[str, Any]:
    """:func:`sample_params`, then mark the trial as fully drawn (what :func:`recover_stale` retries).

    :param trial: an Optuna trial of the study
    :param config: the study
    :return: the suggested values
    """
    params = sample_params(trial, config)
    trial.set_user_attr("sampled", True)
    return params


#: the lock file, in the study's folder, that workers take to claim a trial (:func:`ask_trial`)
ASK_LOCK_FILE = "ask.lock"


def ask_trial(study: Any, study_dir: Path, timeout: float = -1) -> Any:
    """``study.ask()`` under the study folder's lock, so that each waiting trial goes to one worker.

    ``ask`` takes a waiting trial (the baseline, or a retry from :func:`recover_stale`) by reading
    its state and then marking it running. SQLite has no row locks, so two workers asking at once
    could both read it as waiting and both train it, into the same run folders: seen on
    2026-12-22, when both workers of a resumed study trained the retry of trial 3. The lock makes
    the read and the write one step among the workers of this machine.

    :param study: the Optuna study
    :param study_dir: its folder (where the lock file lives)
    :param timeout: seconds to wait for the lock; -1: as long as it takes
    :return: the new trial
    """
    from filelock import FileLock

    with FileLock(Path(study_dir) / ASK_LOCK_FILE, timeout=timeout):
        return study.ask()


#: the lock file, in the study's folder, that a command running the study holds (:func:`study_lock`)
STUDY_LOCK_FILE = "study.lock"


class StudyInUseError(RuntimeError):
    """Another process runs this study: it holds the study folder's :data:`STUDY_LOCK_FILE`."""


@contextmanager
def study_lock(study_dir: Path) -> Iterator[None]:
    """Hold the study folder's lock while this command runs the study; refuse a second command.

    On start, :func:`recover_stale` reads every RUNNING trial as a killed process's. A second
    command on a live study would therefore fail the first one's running trials and train them
    again, and the first command's worker would then stop on ``tell`` (seen 2026-12-22, with two
    one-worker commands on one study). The OS drops the lock when its process dies, so a killed
    command never blocks the next one.

    :param study_dir: the study's folder (where the lock file lives)
    :raises StudyInUseError: another process holds the lock
    """
    from filelock import FileLock, Timeout

    path = Path(study_dir) / STUDY_LOCK_FILE
    lock = FileLock(path)
    try:
        lock.acquire(timeout=0)
    except Timeout:
        raise StudyInUseError(
            f"the study in {study_dir} is being run by another process (it holds {path}): run one "
            "`sagin-fed tune` command per study, with --workers N for more processes"
        ) from None
    try:
        yield
    finally:
        lock.release()


def _finished(study: Any) -> int:
    optuna = _import_optuna()
    states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    return len(study.get_trials(deepcopy=False, states=states))


def _worker(
    config_dict: dict[str, Any],
    study_dir: str,
    storage: str | None,
    quota: int,
    worker: int = 0,
    progress: bool = False,
) -> None:
    """Run ``quota`` trials of the study (ask/tell), in this process (number ``worker``).

    With ``progress``, a line per trial that ends (flushed: a study runs for hours under ``nohup``).
    """
    import torch

    optuna = _import_optuna()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    torch.set_num_threads(1)
    config = StudyConfig(**{**config_dict, "seeds": tuple(config_dict["seeds"])})
    study = load_study(config, Path(study_dir), storage, worker)
    done = failures = 0
    while done < quota:
        trial = ask_trial(study, Path(study_dir))
        group = trial.user_attrs.get("run_group", f"trial{trial.number:04d}")
        trial.set_user_attr("run_group", group)
        params = draw_params(trial, config)

        def report(value: float, step: int, trial: Any = trial, seen: set[int] = set()) -> None:  # noqa: B006
            if step not in seen:  # a resumed run reports its stored validations again
                seen.add(step)
                trial.report(value, step)

        def judge(rates: list[float], trial: Any = trial) -> None:
            trial.set_user_attr(SEED_RATES_ATTR, rates)
            if len(rates) < len(config.seeds) and trial.should_prune():
                raise optuna.TrialPruned(
                    f"{objective_value(rates):.4g} kbps over its first {len(rates)} seeds, below "
                    f"{config.prune_share:g} x the best trial's"
                )

        def say(what: str, trial: Any = trial) -> None:
            if progress:
                print(f"{config.name}: trial {trial.number} {what}", flush=True)

        try:
            value = run_trial(config, params, group, Path(study_dir), report, judge)
        except optuna.TrialPruned as pruned:
            study.tell(trial, state=optuna.trial.TrialState.PRUNED)
            say(f"pruned ({pruned})")
            done += 1
            continue
        except Exception as error:
            study.tell(trial, state=optuna.trial.TrialState.FAIL)
            say(f"failed: {error!r}")
            failures += 1
            if failures >= 3:
                raise
            continue
        study.tell(trial, value)
        say(f"done: {value:.4g} kbps {params}")
        done += 1


def run_study(
    config: StudyConfig,
    out: str | os.PathLike = "tuning",
    storage: str | None = None,
    workers: int = 1,
    into: str | os.PathLike | None = None,
    progress: bool = True,
    baseline: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """Run (or resume) a study to ``config.n_trials`` finished trials and write the best settings.

    :param config: the study
    :param out: the tuning folder; the study lives in ``OUT/STUDY``
    :param storage: Optuna storage URL (default ``sqlite:///OUT/STUDY/study.db``)
    :param workers: processes running trials at once (``spawn``, one torch thread each)
    :param into: hyperparameter file the best settings are merged into (default
        ``OUT/`` :attr:`StudyConfig.merge_file`)
    :param progress: print a line per finished trial
    :param baseline: a hyperparameter file whose entry a new study tries first (:func:`baseline_params`)
    :return: the study's summary (also ``OUT/STUDY/study.json``)
    :raises StudyInUseError: another process runs the study (:func:`study_lock`)
    """
    workers = check_positive_int("workers", workers)
    study_dir = Path(out) / config.name
    study_dir.mkdir(parents=True, exist_ok=True)
    with study_lock(study_dir):
        return _run_study_locked(config, study_dir, storage, workers, into, progress, baseline)


def _run_study_locked(
    config: StudyConfig,
    study_dir: Path,
    storage: str | None,
    workers: int,
    into: str | os.PathLike | None,
    progress: bool,
    baseline: str | os.PathLike | None,
) -> dict[str, Any]:
    """:func:`run_study`'s body, run while this process holds the study's lock."""
    _check_study_file(study_dir, config)
    study = load_study(config, study_dir, storage)
    first = baseline_params(config, baseline) if not study.get_trials(deepcopy=False) else None
    if first is not None:  # a new study: the shipped (or given) settings first (counted in n_trials)
        study.enqueue_trial(first[1], user_attrs={"baseline": first[0]})
    retried = recover_stale(study)
    if retried and progress:
        print(f"{config.name}: trials {retried} were left running by a killed process: retried")
    remaining = config.n_trials - _finished(study)
    if remaining > 0:
        if progress:
            print(
                f"{config.name}: {config.n_trials - remaining} of {config.n_trials} trials done; running {remaining}"
            )
        quotas = [remaining // workers + (i < remaining % workers) for i in range(min(workers, remaining))]
        args = (config.to_dict(), str(study_dir), storage)
        if len(quotas) == 1:
            _worker(*args, quotas[0], 0, progress)
        else:
            context = multiprocessing.get_context("spawn")
            processes = [
                context.Process(target=_worker, args=(*args, q, i, progress)) for i, q in enumerate(quotas)
            ]
            for process in processes:
                process.start()
            try:
                for process in processes:
                    process.join()
            except BaseException:
                for process in processes:
                    process.terminate()
                raise
            if any(p.exitcode for p in processes):
                raise RuntimeError(f"{config.name}: a worker failed; rerun the same command to resume")
        study = load_study(config, study_dir, storage)
    return finish_study(config, study, study_dir, into)


#: StudyConfig fields added after the first studies, at the value those studies ran with (the
#: paper's); the env's (:data:`~sb3_fed.experiments.hparams.ENV_KEYS`) are all here
_LATER_STUDY_FIELDS = {
    "flight": "polar",
    "observation": "paper",
    "offset_scale": None,
    "los": "ones",
    "handover": "paper",
    "phase_logits": "state",
    "element_lr_scale": 1.0,
    "lr_floor": 1.0,
}


def _check_study_file(study_dir: Path, config: StudyConfig) -> None:
    path = study_dir / STUDY_FILE
    record = {"config": config.to_dict()}
    if path.exists():
        stored = json.loads(path.read_text()).get("config")
        mine = {k: v for k, v in record["config"].items() if k != "n_trials"}
        # a study begun before a setting existed ran at its default
        theirs = {**_LATER_STUDY_FIELDS, **(stored or {})}
        theirs = {k: v for k, v in theirs.items() if k != "n_trials"}
        if theirs != mine:
            changed = sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
            raise ValueError(
                f"{study_dir} holds a study of other settings ({', '.join(changed)} differ): use another --out "
                "or the same settings (only --trials may grow)"
            )


def finish_study(
    config: StudyConfig, study: Any, study_dir: Path, into: str | os.PathLike | None = None
) -> dict[str, Any]:
    """Write ``study.json`` and, once a trial completed, the best settings as a hyperparameter file.

    :return: the summary
    """
    optuna = _import_optuna()
    trials = study.get_trials(deepcopy=False)
    counts: dict[str, int] = {}
    for trial in trials:
        counts[trial.state.name] = counts.get(trial.state.name, 0) + 1
    summary: dict[str, Any] = {"config": config.to_dict(), "study": config.name, "trials": counts}
    complete = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]
    if complete:
        best = max(complete, key=lambda t: (t.value, -t.number))
        settings = file_settings(best.params, config)
        summary.update(best_trial=best.number, best_value_kbps=best.value, best_settings=settings)
        env = hp.env_key(config.budget)
        seeds = ", ".join(map(str, config.seeds))
        note = (
            f"sagin-fed tune study {config.name}: best of {counts.get('COMPLETE', 0)} complete and "
            f"{counts.get('PRUNED', 0)} pruned trials (trial {best.number}), mean validated rate "
            f"{best.value:.4g} kbps on tuning seeds {seeds}"
        )
        comments = {f"{env}.{config.method}": note}
        comments.update({f"{env}.{config.method}.{key}": f"trial {best.number}" for key in settings})
        _write_text(study_dir / BEST_FILE, hp.dump({env: {config.method: settings}}, comments))
        target = Path(into) if into else study_dir.parent / config.merge_file
        merge_into(target, env, config.method, settings, note)
        summary["hparams_file"] = str(target)
    summary["written"] = time.strftime("%Y-%m-%d %H:%M:%S")
    _write_text(study_dir / STUDY_FILE, json.dumps(summary, indent=2, sort_keys=True) + "\n")
    return summary


def _write_text(path: Path, text: str) -> None:
    """Atomic write: a temp file beside ``path``, then rename."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def merge_into(path: Path, env: str, method: str, settings: Mapping[str, Any], note: str) -> None:
    """Set ``env.method`` of the hyperparameter file ``path`` to ``settings`` (atomically).

    The file's other entries and their comments (the ``# ...`` after each entry) are kept.
    """
    entries: dict[str, dict[str, dict[str, Any]]] = hp.load(path) if path.exists() else {}
    comments = _read_comments(path) if path.exists() else {}
    entries.setdefault(env, {})[method] = dict(settings)
    comments[f"{env}.{method}"] = note
    _write_text(path, hp.dump(entries, comments))


def _read_comments(path: Path) -> dict[str, str]:
    """The entry comments of a file :func:`~sb3_fed.experiments.hparams.dump` wrote."""
    out, env = {}, None
    for line in path.read_text().splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        body, _, note = line.partition("  # ")
        if not line.startswith(" "):
            env = body.rstrip(":")
        elif line.startswith("  ") and not line.startswith("    ") and note:
            out[f"{env}.{body.strip().rstrip(':')}"] = note
    return out


# --- Ray Tune backend ------------------------------------------------------------------------


def _ray_trainable(params: dict[str, Any], config_dict: dict[str, Any], study_dir: str) -> None:
    """One trial as a Ray Tune function trainable (reports ``rate_kbps``, the mean over its ``seeds`` so far)."""
    import torch
    from ray import tune

    torch.set_num_threads(1)
    config = StudyConfig(**{**config_dict, "seeds": tuple(config_dict["seeds"])})
    group = f"ray-{tune.get_context().get_trial_id()}"

    def judge(rates: list[float]) -> None:  # ASHA compares trials on whole seeds, like the local pruner
        value = objective_value(rates)
        final = {"objective": value} if len(rates) == len(config.seeds) else {}
        tune.report({"rate_kbps": value, "seeds": len(rates)} | final)

    run_trial(config, params, group, Path(study_dir), lambda value, step: None, judge)


def _ray_space(trial: Any, config: StudyConfig) -> None:
    """The define-by-run space of ``OptunaSearch``: :func:`sample_params` (it must return None)."""
    sample_params(trial, config)


def run_study_ray(
    config: StudyConfig, out: str | os.PathLike = "tuning", address: str | None = None
) -> dict[str, Any]:
    """The study on Ray Tune: ``OptunaSearch`` (TPE, define-by-run :func:`sample_params`) and ASHA.

    ASHA's rungs are whole seeds (``time_attr="seeds"``, reduction factor 2): after each seed
    but the last, a trial in the lower half of its rung stops. It is a harder rule than the local
    backend's share of the best, as Tune ships it.

    Tune's state lives in ``OUT/STUDY/.ray``; running the same command again restores it
    (``Tuner.restore(..., resume_errored=True)``). The runs are the same run folders as the
    local backend's (group ``ray-TRIALID``). Needs the ``[ray]`` extra.

    :param config: the study
    :param out: the tuning folder
    :param address: the Ray cluster to join, None for a local Ray
    :return: the best trial's settings and value
    :raises StudyInUseError: another process runs the study (:func:`study_lock`)
    """
    study_dir = (Path(out) / config.name).resolve()
    study_dir.mkdir(parents=True, exist_ok=True)
    with study_lock(study_dir):
        return _run_study_ray_locked(config, study_dir, address)


def _run_study_ray_locked(config: StudyConfig, study_dir: Path, address: str | None) -> dict[str, Any]:
    """:func:`run_study_ray`'s body, run while this process holds the study's lock."""
    from sb3_fed.distributed.ray_tune import ray_session

    optuna = _import_optuna()
    _check_study_file(study_dir, config)
    with ray_session(address):
        from ray import tune
        from ray.tune.schedulers import ASHAScheduler
        from ray.tune.search.optuna import OptunaSearch

        trainable = tune.with_resources(
            tune.with_parameters(_ray_trainable, config_dict=config.to_dict(), study_dir=str(study_dir)),
            {"cpu": 1},
        )
        path = study_dir / ".ray" / "tune"
        if tune.Tuner.can_restore(str(path)):
            tuner = tune.Tuner.restore(str(path), trainable, resume_errored=True)
        else:
            searcher = OptunaSearch(
                space=functools.partial(_ray_space, config=config),  # Tune pickles its searcher
                metric="rate_kbps",
                mode="max",
                sampler=optuna.samplers.TPESampler(seed=_sampler_seed(config)),
            )
            scheduler = ASHAScheduler(
                time_attr="seeds", max_t=len(config.seeds), grace_period=1, reduction_factor=2
            )
            tuner = tune.Tuner(
                trainable,
                tune_config=tune.TuneConfig(
                    search_alg=searcher,
                    scheduler=scheduler,
                    num_samples=config.n_trials,
                    metric="rate_kbps",
                    mode="max",
                ),
                run_config=tune.RunConfig(storage_path=str(study_dir / ".ray"), name="tune"),
            )
        results = tuner.fit()
    finals = [r for r in results if r.metrics and "objective" in r.metrics]
    summary: dict[str, Any] = {
        "config": config.to_dict(),
        "study": config.name,
        "backend": "ray",
        "trials": len(results),
    }
    if finals:
        best = max(finals, key=lambda r: r.metrics["objective"])
        params = {k: v for k, v in best.config.items()}
        settings = file_settings(params, config)
        env = hp.env_key(config.budget)
        note = f"sagin-fed tune --backend ray study {config.name}: best of {len(results)} trials, {best.metrics['objective']:.4g} kbps"
        _write_text(
            study_dir / BEST_FILE, hp.dump({env: {config.method: settings}}, {f"{env}.{config.method}": note})
        )
        summary.update(best_value_kbps=best.metrics["objective"], best_settings=settings)
    _write_text(study_dir / STUDY_FILE, json.dumps(summary, indent=2, sort_keys=True) + "\n")
    return summary


__all__ = [
    "FIRST_TUNING_SEED",
    "STUDY_LOCK_FILE",
    "TUNING_SEEDS",
    "TUNING_VALIDATION_SEED",
    "StudyConfig",
    "StudyInUseError",
    "baseline_params",
    "draw_params",
    "file_settings",
    "finish_study",
    "load_study",
    "merge_into",
    "objective_value",
    "recover_stale",
    "run_study",
    "run_study_ray",
    "run_trial",
    "sample_params",
    "storage_url",
    "study_lock",
    "trial_seed_rates",
    "trial_spec",
]
