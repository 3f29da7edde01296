"""Pilot: tuned-beyond-paper's FedPG-AP with the tied phase vector's per-element offsets on a smaller step.

With ``phase_logits: tied`` the vector is z[m, l] = c[l] + b[m, l], and both c and b take the phase
step (``phase_lr_scale`` times the schedule's). Adam normalises each parameter's step, so c, whose
gradient sums the 120 elements', moves no faster than each b[m], which learns from one element's
share: the offsets wander as fast as the shared row, and the vector ends 0.991 coherent where equal
phases are optimal under the paper's line of sight. Here b takes K times the phase step (c keeps
it), by splitting the phase group of every policy's optimizer into two groups before training.
Trains on tuning federation and seed SEED for 30,000 traces, then validates every node on 10 fresh
environments (seed 3,000,017), as the studies do, and prints a JSON line (in ``offset_step.jsonl``).
Not part of the package.

Usage (from the repository root, about 4 minutes on one core)::

    python results/tuning/pilots/offset_step.py SEED K
"""

import sys
import time

import numpy as np
from pilot_run import build, report

from sb3_fed.common.step_sizes import LR_SCALE

seed = int(sys.argv[1])
k = float(sys.argv[2])
fed, model = build(seed)


def split(policy):
    optimizer = policy.optimizer
    _, phases = optimizer.param_groups
    offsets = policy.phase_logits
    phases["params"] = [p for p in phases["params"] if p is not offsets]
    scale = phases[LR_SCALE]
    optimizer.add_param_group({"params": [offsets], "lr": phases["lr"] * k, LR_SCALE: scale * k})


for policy in [model.policy, *model.node_policies]:
    split(policy)
t = time.time()
model.learn(total_traces=30_000)
n_levels = model.policy.action_dist.n_levels
phases = model.get_node_policy(0).phase_vector_logits().detach().view(-1, n_levels).argmax(-1).numpy()
coherence = abs(np.exp(2j * np.pi * phases / n_levels).mean())
report(model, fed, {"seed": seed, "k": k}, {"coherence": float(coherence), "s": time.time() - t})
