"""Validation of paper Sec. V.D (Figs. 13-14) and the system-model statistics (Figs. 2-3).

Validation (:func:`run_validation`), on the stored runs of ``training_comparison``:

1. Per method, the *median run*: runs ranked by their final total reward (mean of
   ``total_reward`` over the final window, the last 10,000 of 30,000 traces scaled to the
   budget); the median is the run at index n // 2 of the ascending order (the middle one of 5;
   the better one of 2), the worst the first.
2. Its policies in ``eval_runs`` (paper: 100) freshly generated environments per node: node n's
   personalised policy (``predict(obs, node=n)``, deterministic) on its own hotspot profile, with
   new users, activations and fading in every run (:func:`sb3_fed.evaluation.validate_federation`).
3. The reference policies of :mod:`sagin_envs.baselines` (random, aligned-hover, CSI oracle) on
   the same environments as bounds. Every policy is validated with the same seed
   (:data:`VALIDATION_SEED`, outside the training seeds), and the env's randomness does not
   depend on the actions, so the comparison is paired.

Stored in ``DIR/validation/`` (``validation-relative`` for relative thresholds):

=====================  =======================================================================
``summary.csv``        policy, kind (``method`` / ``reference``), label, source run, node
                       (``node_n`` or ``all``), mean rate (kbps), CV, SD, runs
``rate_over_time.csv`` policy, label, kind, node, slot, mean and std over runs of the slot's rate
``rates.csv``          every run's per-slot mean rate: policy, node, run, ``slot_1`` ... ``slot_T``
``validation.json``    the inputs (source runs and their config hashes, seed, runs); ``DONE`` last
=====================  =======================================================================

A finished validation whose inputs are unchanged is skipped; new inputs (e.g. more seeds)
recompute it.

Every seed (:func:`run_seed_validation`), so that claims are decided over seeds, not on the median
run: each finished run of every method validated as above (same environments, seed and runs), then
95 % bootstrap intervals over the seeds (:mod:`sb3_fed.experiments.intervals`), in the same folder:

=====================  =======================================================================
``seeds.csv``          group, label, run, seed, mode (``deterministic``: the paper's protocol;
                       ``sampled``: actions drawn from the policy, torch seeded with the
                       validation seed), node, mean rate (kbps): one row per run, mode and node
``intervals.csv``      kind (``method``: the mean over seeds; ``difference``: a method's mean minus
                       a later one's), mode, group, versus, seeds, estimate, low, high, level,
                       decision (``>``, ``<`` or ``undecided`` for the differences)
``seeds.json``         the inputs (runs and config hashes, seed, runs), written last
=====================  =======================================================================

It needs every run's ``model.zip``; the committed results hold none, so there it is skipped with a
note (a fresh ``sagin-fed run validation`` has them).

System model (:func:`run_system_model`, no training), in ``DIR/system_model/``: ``orbit.csv``
(satellite position, elevation and LR distance over time for both handover rules),
``fas_correlation.csv`` (the port correlation R), ``rate_cdf.csv`` and ``rate_summary.csv``
(FAS vs non-FAS users' rates under the aligned-hover policy, both link budgets),
``users.csv`` (one draw of every hotspot's users) and ``system.json``.
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from tqdm.auto import tqdm

from sagin_envs.baselines import REFERENCE_POLICIES, AlignedHoverPolicy, RandomPolicy
from sagin_envs.channel import port_correlation
from sagin_envs.federation import make_federation
from sagin_envs.files import atomic_path
from sagin_envs.geometry import HANDOVER_RULES, satellite_position
from sagin_envs.hotspot import build_config
from sagin_envs.vector import SAGINVectorEnv
from sb3_fed.evaluation import ValidationResult, model_policy, validate_federation
from sb3_fed.experiments.grid import CONFIG_VERSION, METHODS, Budget, get_budget
from sb3_fed.experiments.intervals import bootstrap_interval, difference_interval
from sb3_fed.experiments.models import load_model, make_run_federation
from sb3_fed.experiments.results import (
    DONE_FILE,
    MODEL_FILE,
    RunData,
    experiment_dir,
    final_window_mean,
    load_manifest,
    load_runs,
    write_json,
)

#: Seed of the validation environments (outside the training seeds 0, 1, ...).
VALIDATION_SEED = 1_000_003
#: Seed of the system-model statistics.
SYSTEM_SEED = 2_000_003
VALIDATION_CONFIG = "validation.json"
SEEDS_CONFIG = "seeds.json"
#: the policies validated for every seed: the mode of each action distribution (the paper's), and samples of it
POLICY_MODES = ("deterministic", "sampled")
#: coverage of the intervals over seeds
INTERVAL_LEVEL = 0.95
SYSTEM_CONFIG = "system.json"
#: quantiles stored for the rate CDFs
CDF_QUANTILES = np.linspace(0.0, 1.0, 201)


def median_and_worst(runs: Sequence[RunData], final_traces: int) -> tuple[RunData, RunData]:
    """The median and the worst run of a group, by final total reward.

    :param runs: the group's finished runs (>= 1)
    :param final_traces: the final window in traces
    :return: (median run, worst run): indices n // 2 and 0 of the ascending order
    """
    if not runs:
        raise ValueError("no finished runs to choose the median from")
    scores = [final_window_mean(run.metrics, "total_reward", final_traces) for run in runs]
    order = sorted(range(len(runs)), key=lambda i: (scores[i], runs[i].spec.seed))
    return runs[order[len(order) // 2]], runs[order[0]]


def _write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        for row in rows:
            writer.writerow([repr(float(v)) if isinstance(v, float | np.floating) else v for v in row])


def read_csv(path: str | os.PathLike) -> list[dict[str, str]]:
    """A stored CSV as a list of rows (strings)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist; run the experiment first (`sagin-fed run ...`)")
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def _seeded(cls: type, seed: int) -> type:
    """``cls`` with its ``seed`` fixed, so ``validate()`` can build it from the env alone."""

    def __init__(self: Any, env: Any) -> None:
        cls.__init__(self, env, seed=seed)

    return type(cls.__name__, (cls,), {"__init__": __init__})


def _reference_policies() -> dict[str, type]:
    return {
        name: _seeded(cls, VALIDATION_SEED) if cls is RandomPolicy else cls
        for name, cls in REFERENCE_POLICIES.items()
    }


def _sources(
    results: str | os.PathLike, budget: str | Budget, threshold_mode: str, source: str, n_runs: int | None
) -> tuple[int, dict[str, list[RunData]], Path, dict[str, Any]]:
    """What both validations read: the number of environments, the runs by group, the output
    folder, and the inputs they share (recorded to skip an unchanged validation)."""
    n_runs = get_budget(budget).eval_runs if n_runs is None else n_runs
    base = {
        "config_version": CONFIG_VERSION,
        "source": source,
        "threshold_mode": threshold_mode,
        "n_runs": n_runs,
        "seed": VALIDATION_SEED,
    }
    return (
        n_runs,
        load_runs(results, source, threshold_mode),
        experiment_dir(results, "validation", threshold_mode),
        base,
    )


def run_validation(
    results: str | os.PathLike,
    budget: str | Budget = "quick",
    threshold_mode: str = "absolute",
    source: str = "training_comparison",
    n_runs: int | None = None,
    progress: bool = True,
) -> Path:
    """Validate the median run of every method of ``source`` and the reference policies (Sec. V.D).

    :param results: the results folder
    :param budget: the budget (its ``eval_runs`` is the default ``n_runs``)
    :param threshold_mode: which variant of ``source`` to read
    :param source: the training experiment
    :param n_runs: fresh environments per node (paper: 100)
    :param progress: a progress bar over the policies
    :return: the validation folder
    """
    manifest = load_manifest(results, source, threshold_mode)
    n_runs, by_group, out, base = _sources(results, budget, threshold_mode, source, n_runs)
    chosen: dict[str, RunData] = {}
    for group, runs in by_group.items():
        if not runs:
            raise FileNotFoundError(
                f"no finished runs of group {group!r} in {experiment_dir(results, source, threshold_mode)}; "
                f"run `sagin-fed run {source}` first"
            )
        chosen[group] = median_and_worst(runs, manifest["final_traces"])[0]
    inputs = {
        **base,
        "deterministic": True,
        "median_runs": {
            g: {"run_id": r.run_id, "config_hash": r.spec.config_hash()} for g, r in chosen.items()
        },
        "seeds": {g: [r.spec.seed for r in runs] for g, runs in by_group.items()},
    }
    config_path = out / VALIDATION_CONFIG
    if (out / DONE_FILE).exists() and config_path.exists() and json.loads(config_path.read_text()) == inputs:
        return out
    (out / DONE_FILE).unlink(missing_ok=True)

    federation = make_run_federation(next(iter(chosen.values())).spec)
    policies: list[tuple[str, str, str, str, Any]] = []  # (name, kind, label, source run, node -> policy)
    for group, run in chosen.items():
        policies.append((group, "method", METHODS[run.spec.method][0], run.run_id, run))
    for name, cls in _reference_policies().items():
        policies.append((name, "reference", name, "", cls))
    bar = None
    if progress:
        bar = tqdm(total=len(policies), unit="policy", desc="validation")
    summary, over_time, raw = [], [], []
    for name, kind, label, run_id, item in policies:
        if kind == "method":
            model, _ = load_model(item.run_dir)
            node_results = validate_federation(
                lambda n, model=model: model_policy(model, node=n),
                federation,
                n_runs=n_runs,
                seed=VALIDATION_SEED,
            )
        else:
            node_results = validate_federation(
                lambda n, cls=item: cls, federation, n_runs=n_runs, seed=VALIDATION_SEED
            )
        for node, result in node_results.items():
            summary.append(
                [name, kind, label, run_id, node, result.mean_rate, result.cv, result.sd, result.n_runs]
            )
            mean, std = result.rates_kbps.mean(axis=0), result.rates_kbps.std(axis=0)
            for slot in range(mean.shape[0]):
                over_time.append([name, label, kind, node, slot + 1, float(mean[slot]), float(std[slot])])
            if node != "all":
                for run, rates in enumerate(result.rates_kbps):
                    raw.append([name, node, run, *map(float, rates)])
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    horizon = len(raw[0]) - 3
    _write_csv(
        out / "summary.csv",
        ["policy", "kind", "label", "source_run", "node", "mean_rate_kbps", "cv", "sd", "n_runs"],
        summary,
    )
    _write_csv(
        out / "rate_over_time.csv",
        ["policy", "label", "kind", "node", "slot", "mean_rate_kbps", "std_rate_kbps"],
        over_time,
    )
    _write_csv(out / "rates.csv", ["policy", "node", "run", *(f"slot_{t + 1}" for t in range(horizon))], raw)
    write_json(config_path, inputs)
    write_json(out / DONE_FILE, {"policies": [p[0] for p in policies], "n_runs": n_runs})
    return out


def validate_model_modes(model: Any, federation: Any, n_runs: int) -> dict[str, dict[str, ValidationResult]]:
    """Validate every node's personalised policy of ``model`` in each of :data:`POLICY_MODES`
    (paper Sec. V.D), on ``n_runs`` fresh environments per node of ``federation``.

    Both modes see the same environments (:data:`VALIDATION_SEED`), and torch is reseeded before
    each, so the sampled policy draws the same actions every time it is validated.

    :param model: a trained FedPG model
    :param federation: the run's federation (:func:`~sb3_fed.experiments.models.make_run_federation`)
    :param n_runs: fresh environments per node
    :return: mode -> node (``"node_0"``, ..., ``"all"``) -> its validation
    """
    results = {}
    for mode in POLICY_MODES:
        deterministic = mode == "deterministic"
        th.manual_seed(VALIDATION_SEED)
        results[mode] = validate_federation(
            lambda n, d=deterministic: model_policy(model, node=n, deterministic=d),
            federation,
            n_runs=n_runs,
            seed=VALIDATION_SEED,
        )
    return results


def run_seed_validation(
    results: str | os.PathLike,
    budget: str | Budget = "quick",
    threshold_mode: str = "absolute",
    source: str = "training_comparison",
    n_runs: int | None = None,
    progress: bool = True,
) -> Path | None:
    """Validate every finished run of ``source`` (not only the median one) and bound each method's
    mean over seeds, and each difference of two methods' means, by a 95 % bootstrap interval.

    :param results: the results folder
    :param budget: the budget (its ``eval_runs`` is the default ``n_runs``)
    :param threshold_mode: which variant of ``source`` to read
    :param source: the training experiment
    :param n_runs: fresh environments per node (paper: 100)
    :param progress: a progress bar over the runs
    :return: the validation folder, or None when some run's model is not on disk (skipped, with a note)
    """
    n_runs, by_group, out, base = _sources(results, budget, threshold_mode, source, n_runs)
    missing = [r.run_id for runs in by_group.values() for r in runs if not (r.run_dir / MODEL_FILE).exists()]
    if missing:
        print(
            f"validation of every seed skipped: {len(missing)} runs have no {MODEL_FILE} "
            f"(e.g. {missing[0]}; committed results hold no models)"
        )
        return None
    inputs = {
        **base,
        "level": INTERVAL_LEVEL,
        "modes": list(POLICY_MODES),
        "runs": {g: {r.run_id: r.spec.config_hash() for r in runs} for g, runs in by_group.items()},
    }
    config_path = out / SEEDS_CONFIG
    if config_path.exists() and json.loads(config_path.read_text()) == inputs:
        return out
    config_path.unlink(missing_ok=True)
    first = next(run for runs in by_group.values() for run in runs)
    federation = make_run_federation(first.spec)
    bar = tqdm(total=sum(map(len, by_group.values())), unit="run", desc="every seed") if progress else None
    rows = []
    per_seed: dict[str, dict[str, list[float]]] = {mode: {} for mode in POLICY_MODES}
    for group, runs in by_group.items():
        for run in runs:
            model, _ = load_model(run.run_dir)
            label = METHODS[run.spec.method][0]
            for mode, node_results in validate_model_modes(model, federation, n_runs).items():
                for node, result in node_results.items():
                    rows.append([group, label, run.run_id, run.spec.seed, mode, node, result.mean_rate])
                per_seed[mode].setdefault(group, []).append(node_results["all"].mean_rate)
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    intervals = []
    for mode, by_method in per_seed.items():
        groups = [g for g, values in by_method.items() if len(values) >= 2]
        for group in groups:
            ci = bootstrap_interval(by_method[group], level=INTERVAL_LEVEL)
            intervals.append(
                ["method", mode, group, "", len(by_method[group]), ci.estimate, ci.low, ci.high, ci.level, ""]
            )
        for i, group in enumerate(groups):
            for other in groups[i + 1 :]:
                ci = difference_interval(by_method[group], by_method[other], level=INTERVAL_LEVEL)
                intervals.append(
                    [
                        "difference",
                        mode,
                        group,
                        other,
                        len(by_method[group]),
                        ci.estimate,
                        ci.low,
                        ci.high,
                        ci.level,
                        ci.decision,
                    ]
                )
    _write_csv(
        out / "seeds.csv", ["group", "label", "run_id", "seed", "mode", "node", "mean_rate_kbps"], rows
    )
    _write_csv(
        out / "intervals.csv",
        ["kind", "mode", "group", "versus", "n_seeds", "estimate", "low", "high", "level", "decision"],
        intervals,
    )
    write_json(config_path, inputs)
    return out


# --- system model (Figs. 2-3) -----------------------------------------------------------------


def _orbit_rows(config: Any) -> list[list[Any]]:
    rows = []
    uav = np.array([config.uav_start[0], config.uav_start[1], config.uav_altitude])
    for rule, cls in HANDOVER_RULES.items():
        handover = cls(config)
        # three serving passes on a fine grid, and the slots an episode samples
        fine = np.linspace(0.0, 3.0 * handover.duration, 600)
        slots = np.arange(config.horizon) * config.slot_duration
        for kind, times in (("continuous", fine), ("slot", slots)):
            position = satellite_position(handover.orbit_angle(times), config)
            offset = position - uav
            distance = np.linalg.norm(offset, axis=-1)
            elevation = np.degrees(np.arcsin(offset[:, 2] / distance))
            for t, p, e, d in zip(times, position, elevation, distance):
                rows.append([rule, kind, float(t), float(p[0]), float(p[2]), float(e), float(d / 1e3)])
    return rows


def _rate_samples(env_kwargs: dict[str, Any], link_budget: str, episodes: int) -> dict[bool, np.ndarray]:
    env = SAGINVectorEnv(episodes, **{**env_kwargs, "link_budget": link_budget})
    policy = AlignedHoverPolicy(env)
    obs, info = env.reset(seed=SYSTEM_SEED)
    samples: dict[bool, list[np.ndarray]] = {True: [], False: []}
    for _ in range(env.config.horizon):
        obs, _, _, truncated, info = env.step(policy(obs, info))
        active, fas, rates = info["active"], info["fas"], info["user_rates_bps"] / 1e3
        for flag in (True, False):
            samples[flag].append(rates[active & (fas == flag)])
        if np.all(truncated):
            break
    env.close()
    return {flag: np.concatenate(values) for flag, values in samples.items()}


def run_system_model(
    exp_dir: str | os.PathLike, budget: str | Budget = "quick", progress: bool = True
) -> Path:
    """Env statistics of the system model (Figs. 2-3); skipped when already stored.

    :param exp_dir: ``DIR/system_model``
    :param budget: its ``system_episodes`` and ``system_env_kwargs`` are used
    :param progress: a progress bar over the steps
    """
    budget = get_budget(budget)
    out = Path(exp_dir)
    inputs = {
        "config_version": CONFIG_VERSION,
        "env_kwargs": budget.system_env_kwargs,
        "episodes": budget.system_episodes,
        "n_hotspots": budget.n_hotspots,
        "seed": SYSTEM_SEED,
    }
    config_path = out / SYSTEM_CONFIG
    if (out / DONE_FILE).exists() and config_path.exists():
        if json.loads(config_path.read_text()).get("inputs") == inputs:
            return out
    (out / DONE_FILE).unlink(missing_ok=True)
    bar = None
    if progress:
        bar = tqdm(total=4, unit="step", desc="system_model")
    config, _ = build_config(**budget.system_env_kwargs)
    _write_csv(
        out / "orbit.csv",
        ["handover", "kind", "time_s", "x_m", "z_m", "elevation_deg", "distance_km"],
        _orbit_rows(config),
    )
    correlation = port_correlation(config.ports, config.fas_size)
    _write_csv(
        out / "fas_correlation.csv", [f"port_{h}" for h in range(correlation.shape[0])], correlation.tolist()
    )
    if bar is not None:
        bar.update(1)
    cdf_rows, summary_rows = [], []
    for link_budget in ("paper", "physical"):
        samples = _rate_samples(budget.system_env_kwargs, link_budget, budget.system_episodes)
        for flag, values in samples.items():
            user = "fas" if flag else "single_antenna"
            if values.size:
                for q, v in zip(CDF_QUANTILES, np.quantile(values, CDF_QUANTILES)):
                    cdf_rows.append([link_budget, user, float(q), float(v)])
            summary_rows.append(
                [
                    link_budget,
                    user,
                    float(values.mean()) if values.size else float("nan"),
                    float(np.median(values)) if values.size else float("nan"),
                    int(values.size),
                ]
            )
        if bar is not None:
            bar.update(1)
    _write_csv(out / "rate_cdf.csv", ["link_budget", "user", "quantile", "rate_kbps"], cdf_rows)
    _write_csv(
        out / "rate_summary.csv",
        ["link_budget", "user", "mean_rate_kbps", "median_rate_kbps", "n_samples"],
        summary_rows,
    )
    federation = make_federation(budget.n_hotspots, seed=0, **budget.system_env_kwargs)
    user_rows = []
    for node in range(federation.n_nodes):
        env = federation.make_vec_env(node, 1)
        _, info = env.reset(seed=SYSTEM_SEED + node)
        for k, (position, fas) in enumerate(zip(info["user_positions"][0], info["fas"][0])):
            user_rows.append([node, k, float(position[0]), float(position[1]), int(fas)])
        env.close()
    _write_csv(out / "users.csv", ["node", "user", "x_m", "y_m", "fas"], user_rows)
    if bar is not None:
        bar.update(1)
        bar.close()
    system = {
        "inputs": inputs,
        "area_m": list(config.area),
        "uav_start_m": [*config.uav_start, config.uav_altitude],
        "ports": list(config.ports),
        "fas_size": list(config.fas_size),
        "horizon": config.horizon,
        "slot_duration_s": config.slot_duration,
        "profiles": [
            {
                "center": list(p.center),
                "spread": list(p.spread),
                "fas_ratio": p.fas_ratio,
                "activation_prob": p.activation_prob,
            }
            for p in federation.profiles
        ],
    }
    write_json(config_path, system)
    write_json(out / DONE_FILE, {"episodes": budget.system_episodes})
    return out


__all__ = [
    "SYSTEM_SEED",
    "VALIDATION_SEED",
    "median_and_worst",
    "read_csv",
    "run_system_model",
    "run_validation",
    "validate_model_modes",
]
