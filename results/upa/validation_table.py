"""The planar-array study's best on the evaluation seeds: one table from the runs' `evaluate.json`.

Each run in `results/upa/validation/train/fedpg-ap_seedS` was trained with `results/upa/tuned.yml`
on federation and seed S, then validated with the reference policies on the same 100 fresh
environments per node (`sagin-fed evaluate RUN --runs 100 --seed 1000003 --references --json
RUN/evaluate.json`). The reference policies do not learn, so each seed pairs the learned policy
with them on identical environments: the differences are bootstrapped per seed (paired).

    python results/upa/validation_table.py

Prints a Markdown table (kbps per seed, the mean with its 95 % bootstrap interval over seeds, and
the learned policy's share of the oracle), the paired differences to aligned-hover and random,
then one JSON line; `--out FILE` also writes that JSON (temp file, then rename).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sagin_envs.files import atomic_path
from sb3_fed.experiments.intervals import bootstrap_interval

HERE = Path(__file__).resolve().parent
POLICIES = ("fedpg-ap", "random", "aligned-hover", "csi-oracle")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=Path, default=HERE / "validation" / "train")
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON line here")
    args = parser.parse_args()

    by_seed: dict[int, dict[str, float]] = {}
    for run in sorted(args.runs.glob("fedpg-ap_seed*")):
        path = run / "evaluate.json"
        if not path.exists():
            print(f"{run.name}: no evaluate.json yet, skipped")
            continue
        results = json.loads(path.read_text())["results"]
        by_seed[int(run.name.removeprefix("fedpg-ap_seed"))] = {
            p: results[p]["all"]["mean_rate_kbps"] for p in POLICIES
        }
    if len(by_seed) < 2:
        raise SystemExit(f"need at least 2 validated seeds in {args.runs}, found {len(by_seed)}")
    seeds = sorted(by_seed)
    rates = {p: np.array([by_seed[s][p] for s in seeds]) for p in POLICIES}

    print("| policy | " + " | ".join(f"seed {s}" for s in seeds) + " | mean [95 % interval] |")
    print("|---|" + "---:|" * (len(seeds) + 1))
    summary: dict[str, object] = {"seeds": seeds}
    for policy in POLICIES:
        ci = bootstrap_interval(rates[policy])
        cells = " | ".join(f"{v:.2f}" for v in rates[policy])
        print(f"| {policy} | {cells} | {ci.estimate:.2f} [{ci.low:.2f}, {ci.high:.2f}] |")
        summary[policy] = {
            "per_seed": rates[policy].tolist(),
            "mean": ci.estimate,
            "interval": [ci.low, ci.high],
        }
    share = rates["fedpg-ap"] / rates["csi-oracle"]
    ci = bootstrap_interval(share)
    print(f"\nFedPG-AP / oracle: {ci.estimate:.1%} [{ci.low:.1%}, {ci.high:.1%}]")
    summary["share_of_oracle"] = {
        "per_seed": share.tolist(),
        "mean": ci.estimate,
        "interval": [ci.low, ci.high],
    }
    for reference in ("aligned-hover", "random"):
        d = bootstrap_interval(rates["fedpg-ap"] - rates[reference])
        print(
            f"FedPG-AP - {reference} (paired): {d.estimate:+.2f} [{d.low:+.2f}, {d.high:+.2f}] kbps, {d.decision}"
        )
        summary[f"minus_{reference}"] = {
            "mean": d.estimate,
            "interval": [d.low, d.high],
            "decision": d.decision,
        }
    line = json.dumps(summary, sort_keys=True)
    print(line)
    if args.out is not None:
        with atomic_path(args.out) as tmp:
            Path(tmp).write_text(line + "\n")


if __name__ == "__main__":
    main()
