"""The sign statistics SignGuard reads, on the SAGIN federation: a measurement, not package code.

Retrains a stored run of ``sagin-fed run byzantine`` (its ``config.json``) for its first epochs and
records, at every aggregation, each node's share of positive and of negative coordinates and its
gradient's norm (``sb3_fed.aggregation.SignGuard.sign_statistics``). The faulty nodes are the run's
own; the run's rule aggregates as it did.

    python results/byzantine_filter/signs.py \
        results/paper/byzantine/sagin-little_is_enough-mean_seed0/config.json --epochs 12
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sb3_fed import FedCallback
from sb3_fed.aggregation import SignGuard
from sb3_fed.experiments.grid import RunSpec
from sb3_fed.experiments.models import build_model


class SignRecorder(FedCallback):
    """Records the sign statistics and norms of the gradients at every aggregation (Alg. 1 line 13)."""

    def __init__(self) -> None:
        super().__init__()
        self.rows: list[dict] = []

    def _on_aggregation(self, data) -> None:
        signs = SignGuard.sign_statistics(data.gradients).numpy()
        self.rows.append(
            {
                "epoch": int(data.epoch),
                "positive": signs[:, 0].tolist(),
                "negative": signs[:, 2].tolist(),
                "norms": data.gradients.detach().double().norm(dim=1).tolist(),
            }
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", help="a byzantine SAGIN run's config.json")
    parser.add_argument("--epochs", type=int, default=12, help="epochs to retrain (default 12)")
    args = parser.parse_args()
    spec = RunSpec.from_dict(json.loads(Path(args.config).read_text())["spec"])
    model = build_model(spec)
    recorder = SignRecorder()
    per_epoch = spec.n_hotspots * sum(spec.local_batch) / 2 + 2 * spec.master_batch  # about, for the budget
    model.learn(total_traces=int(args.epochs * per_epoch), callback=recorder)
    rows = recorder.rows[: args.epochs]
    faulty = list(spec.faulty_nodes)
    honest = [n for n in range(spec.n_hotspots) if n not in faulty]
    print(f"{spec.run_id}: {len(rows)} epochs; faulty nodes {faulty}")
    print("| epoch | positive share per node | negative share per node | norms |")
    print("|---:|---|---|---|")
    for row in rows:
        cells = [
            ", ".join(f"{x:{fmt}}" for x in row[key])
            for key, fmt in (("positive", ".3f"), ("negative", ".3f"), ("norms", ".1f"))
        ]
        print(f"| {row['epoch']} | " + " | ".join(cells) + " |")
    positive = np.array([row["positive"] for row in rows])
    summary = {
        "run": spec.run_id,
        "epochs": len(rows),
        "honest_positive_range": [float(positive[:, honest].min()), float(positive[:, honest].max())],
        "honest_spread_per_epoch_max": float(np.ptp(positive[:, honest], axis=1).max()),
        "faulty_positive_range": (
            [float(positive[:, faulty].min()), float(positive[:, faulty].max())] if faulty else None
        ),
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
