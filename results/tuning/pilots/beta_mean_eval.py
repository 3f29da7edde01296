"""Pilot: the flight Beta's mean instead of its mode as the deterministic flight, on trained runs.

The deterministic policy plays each flight Beta's mode (alpha - 1) / (alpha + beta - 2). A Beta
whose concentrations are small and unequal puts its mode much nearer an edge than its mean
alpha / (alpha + beta), and an edge of the Cartesian step is a full-speed step: the learned UAVs
never slow down. This validates each RUN (a trained run folder with its model) twice, on the
studies' validation (10 fresh environments per node, seed 3,000,017): with the mode, then with the
mean, by patching ``BetaDistribution.mode`` in this process only. No training; prints one JSON
line per run (in ``beta_mean_eval.jsonl``). Not part of the package.

Usage (from the repository root, about a minute per run on one core)::

    python results/tuning/pilots/beta_mean_eval.py RUN [RUN ...]
"""

import json
import sys
from pathlib import Path

import torch

from sb3_fed.distributions import BetaDistribution
from sb3_fed.evaluation import model_policy, validate_federation
from sb3_fed.experiments.models import load_model, make_run_federation

torch.set_num_threads(1)
mode = BetaDistribution.mode


def mean(self):
    return self._clamp(self.distribution.mean)


for run in map(Path, sys.argv[1:]):
    model, spec = load_model(run)
    fed = make_run_federation(spec)
    line = {"run": str(run)}
    for name, rule in (("mode", mode), ("mean", mean)):
        BetaDistribution.mode = rule
        res = validate_federation(
            lambda n, model=model: model_policy(model, node=n), fed, n_runs=10, seed=3000017
        )
        line[name] = round(res["all"].mean_rate, 1)
        line[f"{name}_nodes"] = [round(res[f"node_{n}"].mean_rate) for n in range(fed.n_nodes)]
    print(json.dumps(line), flush=True)
