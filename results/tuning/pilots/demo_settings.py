"""Which settings `make demo` should train with, at its budget.

Trains FedPG-AP at the paper's sizes on federation and seed 0 for TRACES traces with either the
demo's earlier settings (``factored``: sigmoid head, lr 1e-2, factored credit, the pilot values of
``tuned-factored``) or a hyperparameter file's FedPG-AP entry (``options``: ``tuned-beyond-paper``
by default, or the file given as the third argument, e.g. ``results/paper-beyond/hparams.yml``
for the three options), then validates every node's deterministic policy on 20 fresh
environments (seed 0), as the demo does. Not part of the package.

Usage (from the repository root, about a minute each on one core)::

    python results/tuning/pilots/demo_settings.py factored 4500
    python results/tuning/pilots/demo_settings.py options 4500 [FILE]
"""

from __future__ import annotations

import argparse
import time

import torch

from sb3_fed.evaluation import model_policy, validate_federation
from sb3_fed.experiments import hparams as hp
from sb3_fed.experiments.grid import RunSpec
from sb3_fed.experiments.models import build_model, make_run_federation


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("settings", choices=["factored", "options"])
    parser.add_argument("traces", type=int)
    parser.add_argument("file", nargs="?", default="tuned-beyond-paper")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.settings == "factored":
        fields = {"learning_rate": 1e-2, "credit": "factored", "output_activation": "sigmoid"}
    else:
        fields = hp.settings_for(hp.load(args.file), "paper")["fedpg-ap"]
    spec = RunSpec.from_budget(
        "fedpg-ap", "paper", **fields, seed=0, federation_seed=0, total_traces=args.traces
    )
    federation = make_run_federation(spec)
    model = build_model(spec, federation)
    start = time.time()
    model.learn(total_traces=args.traces)
    results = validate_federation(lambda n: model_policy(model, node=n), federation, n_runs=20, seed=0)
    nodes = [round(results[f"node_{n}"].mean_rate) for n in range(federation.n_nodes)]
    print(
        f"{args.settings} {args.traces} traces: {results['all'].mean_rate:.1f} kbps (nodes {nodes}), "
        f"{time.time() - start:.0f} s"
    )


if __name__ == "__main__":
    main()
