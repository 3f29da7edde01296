"""Validate every finished run of a training experiment like `sagin-fed run validation` validates
the training comparison's seeds: each node's personalised policy, deterministic and sampled, on 100
fresh environments of its hotspot (validation seed 1,000,003), the sampled draws seeded the same way.

The runs copied from the training comparison (e.g. initial_partition's e0-1 and thresholds'
(2.5, 3.0)) have no model in a fresh checkout; their rows are taken from the validation's own
`seeds.csv` when the copy's config hash matches, so every group gets its 5 seeds. A run the
runner copied from another experiment of this folder (its `DONE` names it in `reused_from`, e.g.
local_learners' GPOMDP group, a copy of thresholds-relative's (2.5, 3.0)) takes that run's rows
from `analysis/validate-SOURCE.csv`, again only when the config hashes match.

    python results/paper-beyond-offset/analysis/validate_runs.py initial_partition
    python results/paper-beyond-offset/analysis/validate_runs.py thresholds --threshold-mode relative
    python results/paper-beyond-offset/analysis/validate_runs.py local_learners

Output: `RESULTS/analysis/validate-EXPERIMENT[-relative].csv` (`--results`, default this folder) (one row per run, mode and node; resumable:
runs already in it are skipped), then per group the mean over seeds with its 95 % bootstrap interval
and each group's difference to the experiment's (2.5, 3.0) / e0 = 1 / GPOMDP group; the same for the final
training reward (`training`, the sampled policy's total reward over the last 10,000 traces).
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from sagin_envs.files import atomic_path
from sb3_fed.experiments.intervals import bootstrap_interval, difference_interval
from sb3_fed.experiments.models import load_model, make_run_federation
from sb3_fed.experiments.results import (
    experiment_dir,
    final_traces,
    final_window_mean,
    load_runs,
    read_run_config,
)
from sb3_fed.experiments.validation import validate_model_modes

HERE = Path(__file__).resolve().parents[1]
HEADER = ["group", "run_id", "seed", "mode", "node", "mean_rate_kbps"]
REFERENCE_GROUP = {"initial_partition": "e0-1", "thresholds": "t2.5-3.0", "local_learners": "fedpg-ap"}


def _read(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(path.open())) if path.exists() else []


def _write(path: Path, rows: list[list]) -> None:
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(HEADER)
        writer.writerows(rows)


def _reused_rows(results_dir: Path, group: str, run) -> list[list]:
    """The validated rows of the run of another experiment the runner copied this run from, if any."""
    done = json.loads((run.run_dir / "DONE").read_text()) if (run.run_dir / "DONE").exists() else {}
    if "reused_from" not in done:
        return []
    folder, source_id = done["reused_from"].split("/")
    source = results_dir / folder / source_id
    if (
        not (source / "config.json").exists()
        or read_run_config(source).config_hash() != run.spec.config_hash()
    ):
        return []
    return [
        [group, run.run_id, run.spec.seed, r["mode"], r["node"], float(r["mean_rate_kbps"])]
        for r in _read(results_dir / "analysis" / f"validate-{folder}.csv")
        if r["run_id"] == source_id
    ]


def _copied_rows(results_dir: Path, group: str, run, seeds_csv: list[dict[str, str]]) -> list[list]:
    """The validation's rows of the training-comparison run this run is a copy of, if any."""
    if reused := _reused_rows(results_dir, group, run):
        return reused
    source_id = f"fedpg-ap_seed{run.spec.seed}"
    source = results_dir / "training_comparison" / source_id
    if not (source / "config.json").exists():
        return []
    if read_run_config(source).config_hash() != run.spec.config_hash():
        return []
    return [
        [group, run.run_id, run.spec.seed, r["mode"], r["node"], float(r["mean_rate_kbps"])]
        for r in seeds_csv
        if r["run_id"] == source_id
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("experiment", choices=sorted(REFERENCE_GROUP))
    parser.add_argument("--threshold-mode", default=None, choices=["absolute", "relative"])
    parser.add_argument("--runs", type=int, default=100, help="fresh environments per node")
    parser.add_argument(
        "--results", type=Path, default=HERE, help="the results folder (default: the one this script lies in)"
    )
    args = parser.parse_args()
    results_dir = args.results

    folder = experiment_dir(results_dir, args.experiment, args.threshold_mode).name
    out = results_dir / "analysis" / f"validate-{folder}.csv"
    rows = [[r[k] for k in HEADER] for r in _read(out)]
    done = {r[1] for r in rows}
    seeds_csv = _read(results_dir / "validation" / "seeds.csv")
    runs_by_group = load_runs(results_dir, args.experiment, args.threshold_mode)
    for group, runs in runs_by_group.items():
        for run in runs:
            if run.run_id in done:
                continue
            new = _copied_rows(results_dir, group, run, seeds_csv)
            if not new and (run.run_dir / "model.zip").exists():
                model, _ = load_model(run.run_dir)
                by_mode = validate_model_modes(model, make_run_federation(run.spec), args.runs)
                new = [
                    [group, run.run_id, run.spec.seed, mode, node, r.mean_rate]
                    for mode, results in by_mode.items()
                    for node, r in results.items()
                ]
            if not new:
                print(f"{run.run_id}: no model and no validated copy, skipped")
                continue
            rows += new
            _write(out, rows)
            print(f"{run.run_id}: " + ", ".join(f"{r[3]} {float(r[5]):.1f}" for r in new if r[4] == "all"))

    # the sampled policy's training reward: the mean total reward over the final 10,000 traces
    by_group: dict[str, dict[str, list[float]]] = {"training": {}}
    for group, runs in runs_by_group.items():
        for run in runs:
            final = final_window_mean(run.metrics, "total_reward", final_traces(run.spec))
            by_group["training"].setdefault(group, []).append(final)
    for group, _, _, mode, node, rate in rows:
        if node == "all":
            by_group.setdefault(mode, {}).setdefault(group, []).append(float(rate))
    reference = REFERENCE_GROUP[args.experiment]
    print(f"\n{'mode':<14}{'group':<11}{'seeds':>6}{'mean':>9}  95 % interval     vs {reference}")
    for mode, groups in by_group.items():
        for group, values in groups.items():
            if len(values) < 2:
                print(f"{mode:<14}{group:<11}{len(values):>6}{values[0]:>9.1f}")
                continue
            ci = bootstrap_interval(values)
            versus = ""
            if group != reference and len(groups.get(reference, [])) >= 2 and len(values) >= 2:
                d = difference_interval(values, groups[reference])
                versus = f"{d.estimate:+.1f} [{d.low:+.1f}, {d.high:+.1f}] {d.decision}"
            print(
                f"{mode:<14}{group:<11}{len(values):>6}{ci.estimate:>9.1f}  [{ci.low:.1f}, {ci.high:.1f}]  {versus}"
            )


if __name__ == "__main__":
    main()
