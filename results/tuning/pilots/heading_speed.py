"""Pilot: tuned-beyond-paper's FedPG-AP with a flight whose speed is its own action.

With the Cartesian step the displacement is v_max (2 flight - 1), so slowing down means putting
both Beta modes near 0.5, and the learned flights never do: they jitter around their users at
full speed. Here the flight is three values in [0, 1]: a heading (2 h - 1) for its first two
(normalised; no heading hovers) and the speed fraction s of v_max for the third, so the
displacement is v_max s (2 h - 1) / |2 h - 1|, and a low third value hovers whatever the heading.
Done by patching the action space, the action check and the displacement in this process.
Trains on tuning federation and seed SEED for 30,000 traces, validates every node on 10 fresh
environments (seed 3,000,017), as the studies do, and prints a JSON line (in
``heading_speed.jsonl``). Not part of the package.

Usage (from the repository root, about 4 minutes on one core)::

    python results/tuning/pilots/heading_speed.py SEED
"""

import sys
import time

import numpy as np
from gymnasium import spaces
from pilot_run import build, report

from sagin_envs import actions, geometry, hotspot, vector

seed = int(sys.argv[1])
plain_space, plain_validate, plain_displacement = (
    actions.hybrid_action_space,
    actions.validate_action,
    geometry.flight_displacement,
)


def space3(config, seed=None):
    space = plain_space(config, seed)
    space.spaces["flight"] = spaces.Box(0.0, 1.0, shape=(3,), dtype=np.float32)
    return space


def validate3(action, config, num_copies):
    if np.shape(action["flight"])[-1] == 2:  # the federation's hover step (node statistics)
        flight, ris = plain_validate(action, config, num_copies)
        return np.concatenate([flight, np.zeros((len(flight), 1))], axis=-1), ris
    flight = np.clip(np.asarray(action["flight"], dtype=np.float64), 0.0, 1.0).reshape(-1, 3)
    # the plain check on the heading part only; the speed is checked by the clip's range
    heading = flight[:, :2].reshape((*np.shape(action["flight"])[:-1], 2))
    _, ris = plain_validate({"flight": heading, "ris": action["ris"]}, config, num_copies)
    return flight, ris


def displacement3(flight, config, position=None):
    flight = np.asarray(flight, dtype=np.float64)
    if flight.shape[-1] != 3:
        return plain_displacement(flight, config, position)
    heading = 2.0 * flight[:, :2] - 1.0
    length = np.linalg.norm(heading, axis=-1, keepdims=True)
    unit = np.divide(heading, length, out=np.zeros_like(heading), where=length > 0)
    return config.v_max * flight[:, 2:3] * unit


for module in (hotspot, vector):
    module.hybrid_action_space = space3
    module.validate_action = validate3
geometry.flight_displacement = displacement3
fed, model = build(seed)
assert model.policy.action_dist.flight_dim == 3
t = time.time()
model.learn(total_traces=30_000)
report(model, fed, {"seed": seed, "form": "heading-speed"}, {"s": time.time() - t})
