"""How often the faulty node is the one farthest from the median node, in the stored SAGIN runs of
``byzantine``: a measurement, not package code.

Every run's ``metrics.csv`` logs, per epoch, each node's distance to the median node of Alg. 2
(``distance_to_median_node_N``, on what the nodes sent). For each SAGIN group this prints, over
its finished runs, the share of epochs in which node 0 (the faulty node under attack) is the
farthest, its distance over the median of the honest nodes' distances (median over epochs), and
the same share over each run's last 20 epochs.

    python results/byzantine_filter/farthest.py results/paper
"""

from __future__ import annotations

import argparse

import numpy as np

from sb3_fed.experiments.results import load_runs

NODES = 5
LAST = 20


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", help="the results folder holding byzantine/")
    args = parser.parse_args()
    runs = load_runs(args.results, "byzantine")
    print(
        f"{'group':44s} {'runs':>4s} {'node 0 farthest':>16s} {'per seed':>28s} {'distance ratio':>15s} {'last 20':>8s}"
    )
    for group, group_runs in runs.items():
        finished = [r for r in group_runs if r.done and group.startswith("sagin-")]
        if not finished or "-crash-" in group:  # a silent node 0 has no distance to compare
            continue
        shares, ratios, last = [], [], []
        for run in finished:
            d = np.stack([run.metrics[f"distance_to_median_node_{n}"] for n in range(NODES)], axis=1)
            farthest = d.argmax(axis=1) == 0
            shares.append(farthest.mean())
            ratios.append(np.median(d[:, 0] / np.median(d[:, 1:], axis=1)))
            last.append(farthest[-LAST:].mean())
        per_seed = " ".join(f"{100 * s:.0f}" for s in shares)
        print(
            f"{group:44s} {len(finished):4d} {100 * np.mean(shares):15.1f}% {per_seed:>28s} "
            f"{np.median(ratios):15.2f} {100 * np.mean(last):7.1f}%"
        )


if __name__ == "__main__":
    main()
