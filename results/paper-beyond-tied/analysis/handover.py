"""What the learned flight does at a satellite handover: a measurement, not package code.

Plays the median FedPG-AP run of ``results/paper-beyond-tied`` (deterministic, each node's own
policy) on EPISODES fresh episodes per node (reset seeds 1,000,003 + 100 n + e) and prints, slot by
slot and averaged over the nodes and episodes, the UAV's distance to the active users' centroid,
the satellite's normalised x (the observation's first entry; it jumps at a handover, when the
next satellite takes over) and the share of episodes with a handover in that slot. Needs the
run's model.zip (not committed: rerun the grid's training comparison first). With ``freeze`` the
policy is shown the satellite's features (the observation's first 3 entries) of slot 0 in every
slot, while the env runs as usual: whether the flight's late drift follows them.

    python results/paper-beyond-tied/analysis/handover.py [EPISODES] [freeze]
"""

import sys

import numpy as np
import torch

from sb3_fed import FedPG
from sb3_fed.experiments.models import make_run_federation
from sb3_fed.experiments.results import read_run_config

RUN = "results/paper-beyond-tied/training_comparison/fedpg-ap_seed0"
episodes = int(sys.argv[1]) if len(sys.argv) > 1 else 5
freeze = len(sys.argv) > 2 and sys.argv[2] == "freeze"
torch.set_num_threads(1)
spec = read_run_config(RUN)
fed = make_run_federation(spec)
model = FedPG.load(RUN + "/model.zip", env=fed)
horizon = 30
distance = np.zeros((fed.n_nodes, episodes, horizon))
satellite = np.zeros_like(distance)
rate = np.zeros_like(distance)
for node in range(fed.n_nodes):
    env = fed.make_env(node)
    for e in range(episodes):
        obs, info = env.reset(seed=1_000_003 + 100 * node + e)
        first = obs[:3].copy()
        for t in range(horizon):
            users, active = info["user_positions"][:, :2], info["active"].astype(bool)
            centroid = users[active].mean(0) if active.any() else users.mean(0)
            distance[node, e, t] = np.linalg.norm(info["uav_position"][:2] - centroid)
            satellite[node, e, t] = obs[0]
            seen = np.concatenate([first, obs[3:]]) if freeze else obs
            action, _ = model.predict(seen, node=node, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            rate[node, e, t] = reward
            if terminated or truncated:
                break
handover = np.zeros_like(satellite, dtype=bool)
handover[..., 1:] = np.diff(satellite, axis=-1) > 0.5  # x falls slot by slot, then jumps up
print(
    f"satellite features {'frozen at slot 0' if freeze else 'as observed'}; mean rate {rate.mean():.1f} kbps"
)
print("| slot | rate (kbps) | distance to the users (m) | satellite x | episodes with a handover |")
print("|---:|---:|---:|---:|---:|")
for t in range(horizon):
    print(
        f"| {t} | {rate[..., t].mean():.0f} | {distance[..., t].mean():.0f} | {satellite[..., t].mean():+.2f} | "
        f"{100 * handover[..., t].mean():.0f} % |"
    )
