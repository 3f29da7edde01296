"""The numbers of the claims table's grid column for one results folder: a measurement, not package
code.

Per method of ``training_comparison``: the final training reward (mean over the final window,
mean +- std over seeds) and the first epoch's, the median and worst runs' peak and final reward,
Fig. 8's early slope and final std of the local loss; then the validation's rate, CV and SD of
every policy on all nodes.

    python results/paper-beyond-element/analysis/claims.py results/paper-beyond-element
"""

from __future__ import annotations

import argparse

import numpy as np

from sb3_fed.experiments.figures import slope_std_points, validation_summary
from sb3_fed.experiments.results import final_window_mean, load_manifest, load_runs
from sb3_fed.experiments.validation import median_and_worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", help="a results folder with training_comparison/ and validation/")
    args = parser.parse_args()
    window = load_manifest(args.results, "training_comparison")["final_traces"]
    print(
        "| method | final reward | first epoch | median run: seed, peak / final | worst run: seed, peak / final |"
    )
    print("|---|---:|---:|---|---|")
    for group, runs in load_runs(args.results, "training_comparison").items():
        final = {r.run_id: final_window_mean(r.metrics, "total_reward", window) for r in runs}
        finals = np.array(list(final.values()))
        first = np.mean([r.metrics["total_reward"][0] for r in runs])
        median, worst = median_and_worst(runs, window)
        cells = [
            f"{run.spec.seed}, {run.metrics['total_reward'].max():,.0f} / {final[run.run_id]:,.0f}"
            for run in (median, worst)
        ]
        print(
            f"| {group} | {finals.mean():,.0f} ± {finals.std():,.0f} | {first:,.0f} | {cells[0]} | {cells[1]} |"
        )
    print("\n| method | run | early slope / final std of the local loss |")
    print("|---|---|---|")
    for row in slope_std_points(args.results, "training_comparison", "local_loss"):
        print(
            f"| {row['group']} | {row['which']} ({row['run_id']}) | {row['early_slope']:+.2f} / {row['final_std']:.2f} |"
        )
    print("\n| policy | source run | rate (kbps) | CV | SD (kbps per slot) |")
    print("|---|---|---:|---:|---:|")
    for row in validation_summary(args.results):
        if row["node"] == "all":
            print(
                f"| {row['label']} | {row['source_run'] or '-'} | {row['mean_rate_kbps']:.1f} | "
                f"{row['cv']:.3f} | {row['sd']:.1f} |"
            )


if __name__ == "__main__":
    main()
