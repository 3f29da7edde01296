"""Pilot: tuned-beyond-paper's FedPG-AP with the constant phase logits tied across the RIS elements.

The phase vector's logits become z[m, l] = c[l] + b[m, l]: one shared row c of C logits plus each
element's own offsets b (both start at 0, as z does). The gradient of c is the sum of the
elements' gradients, sum_m dL/dz[m, :], so c learns from all M elements at once, where each b[m]
learns from one element's 1/M share of the array gain. c takes its own Adam step with the phase
vector's step size and betas. Done by wrapping the master optimizer's ``step`` (the phase vector is
in the global head, which only the master moves). Trains on tuning federation and seed SEED for
30,000 traces, then validates every node on 10 fresh environments (seed 3,000,017), as the studies
do, and prints a JSON line (in ``tied_phases.jsonl``). With FLOOR, every step size also decays
linearly to FLOOR x over the run, as in ``lr_decay.py``. Not part of the package.

Usage (from the repository root, about 4 minutes on one core)::

    python results/tuning/pilots/tied_phases.py SEED [FLOOR]
"""

import json
import sys
import time

import numpy as np
import torch

from sb3_fed.evaluation import model_policy, validate_federation
from sb3_fed.experiments import hparams as hp
from sb3_fed.experiments.grid import RunSpec
from sb3_fed.experiments.models import build_model, make_run_federation

seed = int(sys.argv[1])
floor = float(sys.argv[2]) if len(sys.argv) > 2 else 1.0
torch.set_num_threads(1)
fields = hp.settings_for(hp.load("tuned-beyond-paper"), "paper")["fedpg-ap"]
spec = RunSpec.from_budget("fedpg-ap", "paper", **fields, seed=seed, federation_seed=seed)
fed = make_run_federation(spec)
model = build_model(spec, fed)
if floor != 1.0:
    lr0 = spec.learning_rate
    model.learning_rate = lambda p: lr0 * (floor + (1 - floor) * p)
    model._setup_lr_schedule()
policy = model.policy
z = policy.phase_logits
n_levels = policy.action_dist.n_levels
optimizer = policy.optimizer
group = next(g for g in optimizer.param_groups if any(p is z for p in g["params"]))
shared = torch.zeros(n_levels, requires_grad=True)
shared_opt = torch.optim.Adam([shared], lr=group["lr"], betas=group["betas"], eps=group["eps"])
plain_step = optimizer.step


def tied_step(closure=None):
    for shared_group in shared_opt.param_groups:
        shared_group["lr"] = group["lr"]  # the schedule's current step for the phase group
    shared.grad = z.grad.detach().view(-1, n_levels).sum(0).clone()
    before = shared.detach().clone()
    plain_step()
    shared_opt.step()
    with torch.no_grad():
        z.view(-1, n_levels).add_(shared.detach() - before)


optimizer.step = tied_step
t = time.time()
model.learn(total_traces=30_000)
res = validate_federation(lambda n: model_policy(model, node=n), fed, n_runs=10, seed=3000017)
phases = model.get_node_policy(0).phase_logits.detach().view(-1, n_levels).argmax(-1).numpy()
coherence = abs(np.exp(2j * np.pi * phases / n_levels).mean())
print(
    json.dumps(
        {
            "seed": seed,
            "floor": floor,
            "rate": res["all"].mean_rate,
            "nodes": [round(res[f"node_{n}"].mean_rate) for n in range(5)],
            "coherence": float(coherence),
            "s": time.time() - t,
        }
    )
)
