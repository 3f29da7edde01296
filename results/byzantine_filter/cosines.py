"""How aligned the SAGIN nodes' gradients are: a measurement on ``filter_kept.py``'s records, not
package code.

For every recorded epoch it rebuilds the Gram matrix of the five gradients from their norms and
pairwise distances (<g_i, g_j> = (|g_i|^2 + |g_j|^2 - d_ij^2) / 2) and prints, per node, the cosine
of its gradient with the mean of the other nodes' gradients: its minimum, median and maximum over
the epochs, and the share of epochs where it is negative. A rule that judges one epoch's
gradients by their direction can only tell a sign-flipping node apart if the honest cosines stay
positive.

    python results/byzantine_filter/cosines.py results/byzantine_filter/*.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def cosines_to_the_others(norms: np.ndarray, distances: np.ndarray) -> np.ndarray:
    """cos(g_n, mean of the other nodes' g) for each node n, from norms and pairwise distances."""
    gram = (norms[:, None] ** 2 + norms[None, :] ** 2 - distances**2) / 2
    total = gram.sum(axis=1) - np.diag(gram)  # <g_n, sum of the others>
    others = gram.sum() - 2 * gram.sum(axis=1) + np.diag(gram)  # |sum of the others|^2
    return total / (norms * np.sqrt(np.maximum(others, 0.0)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("records", nargs="+", help="filter_kept.py's --json files")
    args = parser.parse_args()
    for path in args.records:
        data = json.loads(Path(path).read_text())
        cos = np.array(
            [cosines_to_the_others(np.array(r["norms"]), np.array(r["distances"])) for r in data["epochs"]]
        )
        print(f"{data['summary']['run']} ({len(cos)} epochs)")
        print("| node | min | median | max | negative |")
        print("|---:|---:|---:|---:|---:|")
        for node in range(cos.shape[1]):
            c = cos[:, node]
            print(f"| {node} | {c.min():.3f} | {np.median(c):.3f} | {c.max():.3f} | {(c < 0).mean():.0%} |")


if __name__ == "__main__":
    main()
