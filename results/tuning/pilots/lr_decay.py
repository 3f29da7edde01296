"""Pilot: tuned-beyond-paper's FedPG-AP with its step size decayed linearly to FLOOR x over the run.

SB3's schedule convention (``learning_rate`` as a function of the progress remaining, 1 -> 0):
lr(p) = lr0 (FLOOR + (1 - FLOOR) p), for the master, the nodes and the phase vector alike (its
``phase_lr_scale`` is kept). Trains on tuning federation and seed SEED for 30,000 traces, then
validates every node on 10 fresh environments (seed 3,000,017), as the studies do, and prints a
JSON line (in ``lr_decay.jsonl``). Not part of the package.

Usage (from the repository root, about 4 minutes on one core)::

    python results/tuning/pilots/lr_decay.py SEED FLOOR
"""

import json
import sys
import time

import torch

from sb3_fed.evaluation import model_policy, validate_federation
from sb3_fed.experiments import hparams as hp
from sb3_fed.experiments.grid import RunSpec
from sb3_fed.experiments.models import build_model, make_run_federation

seed, floor = int(sys.argv[1]), float(sys.argv[2])
torch.set_num_threads(1)
fields = hp.settings_for(hp.load("tuned-beyond-paper"), "paper")["fedpg-ap"]
spec = RunSpec.from_budget("fedpg-ap", "paper", **fields, seed=seed, federation_seed=seed)
fed = make_run_federation(spec)
model = build_model(spec, fed)
lr0 = spec.learning_rate
model.learning_rate = lambda p: lr0 * (floor + (1 - floor) * p)
model._setup_lr_schedule()
t = time.time()
model.learn(total_traces=30_000)
res = validate_federation(lambda n: model_policy(model, node=n), fed, n_runs=10, seed=3000017)
print(
    json.dumps(
        {
            "seed": seed,
            "floor": floor,
            "rate": res["all"].mean_rate,
            "nodes": [round(res[f"node_{n}"].mean_rate) for n in range(5)],
            "s": time.time() - t,
        }
    )
)
