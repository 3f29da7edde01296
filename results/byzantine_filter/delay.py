"""How far behind the attack-free federation each SAGIN cell of ``byzantine`` ends: a measurement,
not package code.

For every SAGIN group with an attack it takes the honest nodes' total reward (the mean over seeds,
on a common grid of traces), averages its last 2,000 traces, and finds the traces at which the
attack-free mean rule's curve, on the same honest nodes, first reached that value. A cell that
ends where the attack-free runs were at T traces is that far behind them.

    python results/byzantine_filter/delay.py results/paper
"""

from __future__ import annotations

import argparse

import numpy as np

from sb3_fed.experiments.figures import curve_mean_std, honest_reward
from sb3_fed.experiments.results import load_runs

GRID = 400
LAST = 2000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", help="the results folder holding byzantine/")
    args = parser.parse_args()
    runs = load_runs(args.results, "byzantine")
    references: dict[tuple[int, ...], tuple[np.ndarray, np.ndarray]] = {}

    def attack_free(faulty: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
        """The attack-free curve on the nodes outside ``faulty``: traces, best value reached so far."""
        if faulty not in references:
            free = [honest_reward(r, set(faulty)) for r in runs["sagin-none-mean"]]
            traces, mean, _ = curve_mean_std(free, "honest_reward", GRID)
            references[faulty] = traces, np.maximum.accumulate(mean)
        return references[faulty]

    print("| cell | runs | honest reward, last 2,000 traces | attack-free reached it at (traces) |")
    print("|---|---:|---:|---:|")
    for group, cell in runs.items():
        if not group.startswith("sagin-") or group.startswith("sagin-none-") or not cell:
            continue
        traces, reached = attack_free(tuple(cell[0].spec.faulty_nodes))
        x, mean, _ = curve_mean_std([honest_reward(r) for r in cell], "honest_reward", GRID)
        last = float(mean[x >= x[-1] - LAST].mean())
        at = float(np.interp(last, reached, traces))
        print(f"| {group} | {len(cell)} | {last:.0f} | {at:,.0f} |")


if __name__ == "__main__":
    main()
