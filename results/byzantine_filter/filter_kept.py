"""What a selecting rule (FedPG-BR's filter, Multi-Krum) keeps on the SAGIN federation: a
measurement, not package code.

Retrains a stored run of ``sagin-fed run byzantine`` (its ``config.json``) for its first epochs and
records, at every aggregation, the nodes the rule keeps, the norms and distances of the gradients
it was sent and, for FedPG-BR's filter, its round (R1 / R2) and thresholds. The faulty nodes are
the run's own.

    python results/byzantine_filter/filter_kept.py \
        results/paper/byzantine/sagin-sign_flip-fedpg_br_seed2/config.json --epochs 25 \
        --json results/byzantine_filter/sign_flip-fedpg_br-seed2.json
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path

import numpy as np
import torch as th

from sb3_fed import FedCallback
from sb3_fed.aggregation import AggregationStrategy
from sb3_fed.experiments.grid import RunSpec
from sb3_fed.experiments.models import build_model

#: the rules that record which nodes they keep (``rule.selected``)
SELECTING = ("fedpg_br", "multi_krum", "krum")


class FilterRecorder(FedCallback):
    """Records the rule's decision at every aggregation (Alg. 1 line 13)."""

    def __init__(self, rule: AggregationStrategy) -> None:
        super().__init__()
        self.rule = rule
        self.rows: list[dict] = []

    def _on_aggregation(self, data) -> None:
        points = data.gradients.detach().double()
        distances = th.cdist(points, points).numpy()
        self.rows.append(
            {
                "epoch": int(data.epoch),
                "round": getattr(self.rule, "last_rule", "-"),
                "kept": np.asarray(self.rule.selected, dtype=bool).tolist(),
                "thresholds": [float(x) for x in getattr(self.rule, "last_thresholds", (np.nan, np.nan))],
                "norms": points.norm(dim=1).tolist(),
                "distances": distances.tolist(),
            }
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "config", help=f"a byzantine run's config.json (aggregation one of {', '.join(SELECTING)})"
    )
    parser.add_argument("--epochs", type=int, default=25, help="epochs to retrain (default 25)")
    parser.add_argument("--json", help="write every epoch's record here")
    args = parser.parse_args()
    spec = RunSpec.from_dict(json.loads(Path(args.config).read_text())["spec"])
    if spec.aggregation not in SELECTING:
        parser.error(
            f"the run aggregates with {spec.aggregation!r}, which keeps no nodes; use one of {SELECTING}"
        )
    model = build_model(spec)
    recorder = FilterRecorder(model.aggregation_strategy)
    per_epoch = spec.n_hotspots * sum(spec.local_batch) / 2 + 2 * spec.master_batch  # about, for the budget
    model.learn(total_traces=int(args.epochs * per_epoch), callback=recorder)
    rows = recorder.rows[: args.epochs]
    faulty = list(spec.faulty_nodes)
    honest = [n for n in range(spec.n_hotspots) if n not in faulty]
    kept = np.array([row["kept"] for row in rows])
    print(f"{spec.run_id}: {len(rows)} epochs; faulty nodes {faulty}")
    print("| epoch | round | kept | R1 threshold | gradient norms | faulty node's distances |")
    print("|---:|---|---|---:|---|---|")
    for row in rows:
        norms = ", ".join(f"{x:.1f}" for x in row["norms"])
        far = "; ".join(", ".join(f"{x:.1f}" for x in row["distances"][f]) for f in faulty)
        mask = "".join("x" if k else "." for k in row["kept"])
        print(f"| {row['epoch']} | {row['round']} | {mask} | {row['thresholds'][0]:.1f} | {norms} | {far} |")
    summary = {
        "run": spec.run_id,
        "epochs": len(rows),
        "faulty_kept_share": float(kept[:, faulty].mean()) if faulty else None,
        "honest_kept_share": float(kept[:, honest].mean()),
        "r2_share": float(np.mean([row["round"] == "R2" for row in rows])),
    }
    print(json.dumps(summary))
    if args.json:
        path = Path(args.json)
        with tempfile.NamedTemporaryFile("w", dir=path.parent, delete=False, suffix=".tmp") as handle:
            json.dump({"summary": summary, "epochs": rows}, handle)
        os.replace(handle.name, path)


if __name__ == "__main__":
    main()
