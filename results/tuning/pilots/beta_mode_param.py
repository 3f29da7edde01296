"""Pilot: tuned-beyond-paper's FedPG-AP with the flight Betas parametrised by mode and concentration.

With alpha = 1 + softplus(x_alpha) and beta = 1 + softplus(x_beta), the trained runs' flight Betas
end with one concentration pinned at 1.00 (e.g. Beta(7, 1.01) on both axes on tuning seed 101,
node 3, in nearly every slot): softplus's gradient has vanished there, the mode sits at the edge,
and an edge of the Cartesian step is a full-speed step, so the UAV cannot learn to slow down
near its users. Here each Beta is alpha = 1 + mu s, beta = 1 + (1 - mu) s with its mode
mu = sigmoid(x_1) and one excess concentration s = softplus(x_2), by patching
``BetaDistribution.proba_distribution`` in this process with ``pilots.py``'s
``beta_mode_concentration`` (its ``beta-mean`` variant, there on the paper's polar flight). Trains on tuning federation and seed SEED for
30,000 traces, then validates every node on 10 fresh environments (seed 3,000,017), as the studies
do, and prints a JSON line (in ``beta_mode_param.jsonl``). Not part of the package.

Usage (from the repository root, about 5 minutes on one core)::

    python results/tuning/pilots/beta_mode_param.py SEED
"""

import sys
import time

from pilot_run import build, report
from pilots import beta_mode_concentration

from sb3_fed.distributions import BetaDistribution

BetaDistribution.proba_distribution = beta_mode_concentration
seed = int(sys.argv[1])
fed, model = build(seed)
t = time.time()
model.learn(total_traces=30_000)
report(model, fed, {"seed": seed, "flight": "mode-concentration"}, {"s": round(time.time() - t)})
