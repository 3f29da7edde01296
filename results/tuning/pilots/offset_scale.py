"""Pilot: tuned-beyond-paper's FedPG-AP with the users' offsets from the UAV on a shorter scale.

The relative observation appends each active user's offset from the UAV divided by the hotspot's
half-width (500 m), so the last 12 m step toward a user moves its feature by 0.024. Here the
offset d of each user is divided by max(SCALE, |d|) instead: within SCALE metres it is d / SCALE
(a 12 m step moves it by 12 / SCALE), beyond it the unit vector toward the user (its direction
only). Done by wrapping ``HotspotSimulator.observation`` in this process; the observation's size is
unchanged. Trains on tuning federation and seed SEED for 30,000 traces, then validates every
node on 10 fresh environments (seed 3,000,017), as the studies do, and prints a JSON line (in
``offset_scale.jsonl``). Not part of the package.

Usage (from the repository root, about 4 minutes on one core)::

    python results/tuning/pilots/offset_scale.py SEED SCALE
"""

import sys
import time

import numpy as np
from pilot_run import build, report

from sagin_envs import simulator

seed = int(sys.argv[1])
scale = float(sys.argv[2])
plain_observation = simulator.HotspotSimulator.observation


def short_offsets(self):
    obs = plain_observation(self)
    k = self.config.n_users
    d = (self.users[..., :2] - self.uav[:, None, :2]) * self.active[..., None]
    norm = np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), scale)
    obs[:, -2 * k :] = (d / norm).reshape(self.num_copies, -1).astype(np.float32)
    return obs


simulator.HotspotSimulator.observation = short_offsets
fed, model = build(seed)
t = time.time()
model.learn(total_traces=30_000)
report(model, fed, {"seed": seed, "scale": scale}, {"s": time.time() - t})
