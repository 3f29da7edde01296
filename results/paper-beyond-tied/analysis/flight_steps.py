"""How the learned flight steps, by the UAV's distance to the active users: a measurement, not package code.

Plays the median FedPG-AP run of ``results/paper-beyond-tied`` (deterministic, each node's own
policy) on 6 fresh episodes per node (reset seeds 1,000,003 + 100 n + e) and prints, for bands of
the UAV's distance to the active users' centroid before the step, the mean length of its step (m
per slot; v_max is 12), its component toward that centroid and the rest (sideways). Needs the
run's model.zip (not committed: rerun the grid's training comparison first). RUN, if given, is
another run folder to play the same way.

    python results/paper-beyond-tied/analysis/flight_steps.py [RUN]
"""

import sys

import numpy as np
import torch

from sb3_fed import FedPG
from sb3_fed.experiments.models import make_run_federation
from sb3_fed.experiments.results import read_run_config

RUN = sys.argv[1] if len(sys.argv) > 1 else "results/paper-beyond-tied/training_comparison/fedpg-ap_seed0"
BANDS = ((0, 25), (25, 50), (50, 75), (75, 100), (100, 150), (150, 400))
EPISODES, HORIZON = 6, 30

torch.set_num_threads(1)
spec = read_run_config(RUN)
fed = make_run_federation(spec)
model = FedPG.load(RUN + "/model.zip", env=fed)
rows = []  # (distance before the step, component toward the users, sideways, step length)
for node in range(fed.n_nodes):
    env = fed.make_env(node)
    for e in range(EPISODES):
        obs, info = env.reset(seed=1_000_003 + 100 * node + e)
        for _ in range(HORIZON):
            users, active = info["user_positions"][:, :2], info["active"].astype(bool)
            centroid = users[active].mean(0) if active.any() else users.mean(0)
            before = info["uav_position"][:2].copy()
            action, _ = model.predict(obs, node=node, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            step = info["uav_position"][:2] - before
            offset = centroid - before
            distance = float(np.linalg.norm(offset))
            unit = offset / max(distance, 1e-9)
            toward = float(step @ unit)
            rows.append(
                (distance, toward, float(np.linalg.norm(step - toward * unit)), float(np.linalg.norm(step)))
            )
            if terminated or truncated:
                break
rows = np.array(rows)
print("| distance to the users (m) | steps | step length (m) | toward the users (m) | sideways (m) |")
print("|---|---:|---:|---:|---:|")
for low, high in BANDS:
    band = rows[(rows[:, 0] >= low) & (rows[:, 0] < high)]
    if len(band):
        print(
            f"| {low}-{high} | {len(band)} | {band[:, 3].mean():.1f} | {band[:, 1].mean():+.1f} | {band[:, 2].mean():.1f} |"
        )
