"""What a phase controller must do under ``los="upa"``: reference policies with one half changed.

Not part of the package: a measurement for the factored-credit issue's ``los="upa"`` question
(docs/results.md, "Planar-array line of sight"). On a federation with ``los="upa"`` and
``handover="elevation"`` each node plays ``--episodes`` fresh episodes as the copies of one vector
env, and every policy below sees the same users, activations and fading (the env's randomness does
not depend on the actions), so the rows are paired:

- ``random``, ``aligned-hover``, ``csi-oracle``: the package's references;
- ``oracle-flight+equal-phases``: the oracle's flight, all phases equal (what the flight is worth);
- ``aligned-flight+oracle-phases``: aligned-hover's flight, the phases co-phased by the oracle for
  the position it reaches (what the phases are worth);
- ``oracle+los-phases``: the oracle's flight, the phases co-phased for the LR link's line of sight
  only, not the slot's NLoS fading, which the observation does not hold (about the best a policy
  that reads the observation can do);
- ``oracle+centroid-ramp``: the oracle's flight, the phases the linear ramp that co-phases the
  satellite with the direction of the served users' centroid, -pi (i U_x + j U_y) on element
  (i, j) with U the sum of the two unit directions' horizontal parts (a rule of geometry alone);
- ``oracle+best-ramp``: the same, with the best ramp by the slot's expected rate, searched on a 41 x 41 grid of U in
  [-2, 2]^2 and then a 41 x 41 grid of step 0.005 around the best (what a head that outputs one ramp per slot could reach);
- ``oracle+phases-of-slot-0``: the oracle, but the phases of each episode's first slot are held for
  the whole episode (open-loop phases that know the episode's start);
- ``oracle+phases-one-slot-late``: the oracle, playing the phases it chose for the previous slot
  (how fast the best phases change);
- ``oracle+phases-for-all-users``: the oracle's flight, the phases co-phased for all K users
  instead of the slot's active ones (a map that needs no activity flags);
- ``oracle+best-constant-phases``: the oracle's flight with one phase vector per node for every
  episode and slot, the best of the slot-0 oracle phases of ``--episodes`` other episodes (what
  ``phase_logits="constant"`` could reach at most, roughly: a vector that ignores the state);
- ``oracle+phase-noise-S``: the oracle, its phases perturbed by Gaussian noise of S radians before
  the quantisation to C levels (how precisely a learned phase map must track the geometry).

With ``--run RUN`` (a trained run folder) it measures that run's policy instead, deterministic, on
its own federation: its rate; its flight with the LoS co-phasing of ``oracle+los-phases`` (what its
phases lose); and the RMS error of its phases against that co-phasing at the positions it flies
to, after removing the best common rotation (which changes no rate), in radians (uniform random
phases: about 1.72 for M = 120).

Run: ``python results/upa/limits.py --seed 101 --episodes 10 --out results/upa/limits-seed101.json``
or ``python results/upa/limits.py --run results/upa/state/train/fedpg-ap_seed101 --episodes 10``.
Prints a table, then a JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import numpy as np

from sagin_envs import make_federation
from sagin_envs.baselines import AlignedHoverPolicy, CSIOraclePolicy, RandomPolicy, _served, rollout
from sagin_envs.geometry import fly

ENV = {"los": "upa", "handover": "elevation"}
NOISE = (0.25, 0.5, 1.0)


def cophased(oracle: CSIOraclePolicy, obs, flight, los_only: bool = False, all_users: bool = False):
    """The oracle's co-phasing (phase indices, (B, M)) at the position the move ``flight`` reaches.

    :param los_only: co-phase for the LR link's LoS part instead of the slot's channel (no fading)
    :param all_users: co-phase for every user instead of the slot's served ones
    """
    n, config, channel = oracle.num_envs, oracle.config, oracle.channel
    uav, users, active = oracle._state(obs)
    moved = fly(uav, np.asarray(flight, dtype=np.float64).reshape(n, 2), config)
    if los_only:
        lr = channel.los.lr(np.broadcast_to(oracle.base.simulator.satellite, moved.shape), moved)
    else:
        lr = np.asarray(oracle.base.oracle_lr_channel())
    scale = channel.ru_scale(moved, users).reshape(n, 1, -1)
    steering = channel.los.ru_steering(moved, users).reshape(n, 1, config.n_users, -1)
    served = np.ones_like(active) if all_users else _served(active)
    weight = scale * served[:, None, :]
    return oracle._quantise(oracle._cophase(lr.reshape(n, 1, config.n_elements), weight, steering))[:, 0]


class AlignedFlightOraclePhases(CSIOraclePolicy):
    """Aligned-hover's move; the oracle's co-phasing for the position that move reaches."""

    def __init__(self, env) -> None:
        super().__init__(env)
        self.hover = AlignedHoverPolicy(env)

    def __call__(self, obs, info=None):
        flight = np.asarray(self.hover(obs, info)["flight"])
        return self._action(flight.reshape(self.num_envs, 2), cophased(self, obs, flight))


class LoSPhases(CSIOraclePolicy):
    """The oracle's move; phases co-phased for the LR link's LoS part (no fading) at the reached position."""

    def phases_at(self, obs, flight):
        """The LoS co-phasing (phase indices, (B, M)) for the served users, after the move ``flight``."""
        return cophased(self, obs, flight, los_only=True)

    def __call__(self, obs, info=None):
        flight = np.asarray(super().__call__(obs, info)["flight"]).reshape(self.num_envs, 2)
        return self._action(flight, self.phases_at(obs, flight))


class RampPhases(CSIOraclePolicy):
    """The oracle's move; the RIS plays one linear phase ramp, toward the centroid or the best of a grid."""

    def __init__(self, env, best: bool) -> None:
        super().__init__(env)
        self.best = best
        axis = np.linspace(-2.0, 2.0, 41)
        ux, uy = np.meshgrid(axis, axis, indexing="ij")
        self.grid = np.stack([ux.ravel(), uy.ravel()], axis=-1)  # (G, 2)
        fine = np.linspace(-0.1, 0.1, 41)
        fx, fy = np.meshgrid(fine, fine, indexing="ij")
        self.fine = np.stack([fx.ravel(), fy.ravel()], axis=-1)

    def __call__(self, obs, info=None):
        flight = np.asarray(super().__call__(obs, info)["flight"]).reshape(self.num_envs, 2)
        uav, users, active = self._state(obs)
        moved = fly(uav, flight, self.config)
        served = _served(active)
        satellite = np.broadcast_to(self.base.simulator.satellite, moved.shape)
        to_sat = satellite - moved
        u_sat = (to_sat / np.linalg.norm(to_sat, axis=-1, keepdims=True))[:, :2]
        offsets = self.channel.los.offsets  # (M, 2): element (i, j)
        if not self.best:
            centroid = (users * served[..., None]).sum(axis=1) / served.sum(axis=1, keepdims=True)
            to_c = centroid - moved
            ramp = u_sat + (to_c / np.linalg.norm(to_c, axis=-1, keepdims=True))[:, :2]  # (B, 2)
            return self._action(flight, self._quantise(-np.pi * ramp @ offsets.T))
        lr = self.channel.los.lr(satellite, moved)  # (B, M)
        steering = self.channel.los.ru_steering(moved, users)  # (B, K, M)
        scale = self.channel.ru_scale(moved, users)[:, None, :]
        # a ramp's beam is about 2 / rows wide in U, so search coarse, then 0.005 around the best
        ramps = np.broadcast_to(self.grid, (self.num_envs, *self.grid.shape))
        for _ in range(2):
            ris = self._quantise(-np.pi * ramps @ offsets.T)  # (B, G, M)
            c = lr[:, None, :] * np.exp(2j * np.pi * ris / self.config.phase_levels)
            los_power = np.abs(np.einsum("bgm,bkm->bgk", c, steering)) ** 2
            power = np.full(los_power.shape, float(self.config.n_elements))
            score = (self._efficiency(scale**2, los_power, power) * served[:, None, :]).sum(axis=-1)
            best = np.argmax(score, axis=-1)
            chosen = ris[np.arange(self.num_envs), best]
            ramps = ramps[np.arange(self.num_envs), best][:, None, :] + self.fine
        return self._action(flight, chosen)


class AllUsersPhases(CSIOraclePolicy):
    """The oracle's move; phases co-phased for every user, active or not, at the reached position."""

    def __call__(self, obs, info=None):
        flight = np.asarray(super().__call__(obs, info)["flight"]).reshape(self.num_envs, 2)
        return self._action(flight, cophased(self, obs, flight, all_users=True))


class OracleWithPhases:
    """The oracle's flight; phases from ``phases(ris, t)`` (ris: the oracle's own, (B, M))."""

    def __init__(self, env, phases) -> None:
        self.oracle = CSIOraclePolicy(env)
        self.phases = phases
        self.base = env.unwrapped

    def __call__(self, obs, info=None):
        action = self.oracle(obs, info)
        return {"flight": action["flight"], "ris": self.phases(action["ris"], self.base.simulator.t)}


def held_from_slot_0(env):
    store = {}

    def phases(ris, t):
        if t == 0:
            store["ris"] = ris.copy()
        return store["ris"]

    return OracleWithPhases(env, phases)


def one_slot_late(env):
    store = {}

    def phases(ris, t):
        played = ris if t == 0 else store["ris"]
        store["ris"] = ris.copy()
        return played

    return OracleWithPhases(env, phases)


def noisy(env, sigma, rng):
    levels = env.unwrapped.config.phase_levels
    policy = OracleWithPhases(env, None)

    def phases(ris, t):
        phase = 2 * np.pi * ris / levels + rng.normal(0.0, sigma, size=ris.shape)
        return policy.oracle._quantise(phase)  # to the C levels, as the oracle's own phases

    policy.phases = phases
    return policy


class Recorder:
    """Plays ``policy`` and records its phases' RMS error against the LoS co-phasing where it flies."""

    def __init__(self, env, policy) -> None:
        self.policy = policy
        self.los = LoSPhases(env)
        self.errors: list[np.ndarray] = []

    def __call__(self, obs, info=None):
        action = self.policy(obs, info)
        flight = np.asarray(action["flight"]).reshape(self.los.num_envs, 2)
        best = np.asarray(self.los.phases_at(obs, flight))
        levels = self.los.config.phase_levels
        diff = np.exp(2j * np.pi * (np.asarray(action["ris"]).reshape(best.shape) - best) / levels)
        rotation = diff.mean(axis=-1, keepdims=True)
        residual = np.angle(diff * np.conj(rotation / np.maximum(np.abs(rotation), 1e-12)))
        self.errors.append(np.sqrt(np.mean(residual**2, axis=-1)))
        return action


class WithLoSPhases:
    """``policy``'s flight; the LoS co-phasing at the position it reaches."""

    def __init__(self, env, policy) -> None:
        self.policy = policy
        self.los = LoSPhases(env)

    def __call__(self, obs, info=None):
        flight = np.asarray(self.policy(obs, info)["flight"]).reshape(self.los.num_envs, 2)
        return self.los._action(flight, self.los.phases_at(obs, flight))


def measure_run(run: str, episodes: int) -> dict:
    from sb3_fed.evaluation import model_policy
    from sb3_fed.experiments.models import load_model, make_run_federation

    model, spec = load_model(run)
    federation = make_run_federation(spec)
    rows: dict[str, list[float]] = {}
    for node in range(federation.n_nodes):
        env = federation.make_vec_env(node, episodes)
        seed = int(np.random.SeedSequence(spec.federation_seed, spawn_key=(node,)).generate_state(1)[0])
        learned = model_policy(model, node=node)
        recorder = Recorder(env, learned)
        rows.setdefault("learned", []).append(
            float(rollout(env, recorder, seed=seed)["mean_rate_kbps"].mean())
        )
        rows.setdefault("phase-rms-error-rad", []).append(float(np.mean(recorder.errors)))
        with_los = WithLoSPhases(env, learned)
        rows.setdefault("learned-flight+los-phases", []).append(
            float(rollout(env, with_los, seed=seed)["mean_rate_kbps"].mean())
        )
        for name, policy in (("random", RandomPolicy(env, seed=seed)), ("csi-oracle", CSIOraclePolicy(env))):
            rows.setdefault(name, []).append(float(rollout(env, policy, seed=seed)["mean_rate_kbps"].mean()))
    return {"run": run, "method": spec.method, "federation_seed": spec.federation_seed, "rows": rows}


def slot0_phases(env, seed):
    """The oracle's slot-0 phases of each copy's episode: (B, M)."""
    oracle = CSIOraclePolicy(env)
    obs, info = env.reset(seed=seed)
    return np.asarray(oracle(obs, info)["ris"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seed", type=int, default=101, help="federation seed (default 101)")
    parser.add_argument("--episodes", type=int, default=10, help="fresh episodes per node (default 10)")
    parser.add_argument("--out", default=None, help="also write the numbers to this JSON file")
    parser.add_argument("--run", default=None, help="a trained run folder: measure its policy instead")
    args = parser.parse_args()
    start = time.time()
    if args.run:
        result = measure_run(args.run, args.episodes)
        print(f"{result['method']} {args.run}, {args.episodes} episodes per node, deterministic")
        print("| | per node | mean |")
        print("|---|---|---:|")
        for name, values in result["rows"].items():
            print(f"| {name} | {', '.join(f'{v:.2f}' for v in values)} | {np.mean(values):.2f} |")
        result["seconds"] = round(time.time() - start, 1)
        write(result, args.out)
        return
    federation = make_federation(5, seed=args.seed, **ENV)
    rows: dict[str, list[float]] = {}
    for node in range(federation.n_nodes):
        env = federation.make_vec_env(node, args.episodes)
        seed = int(np.random.SeedSequence(args.seed, spawn_key=(node,)).generate_state(1)[0])
        rng = np.random.default_rng(seed)
        policies = {
            "random": RandomPolicy(env, seed=seed),
            "aligned-hover": AlignedHoverPolicy(env),
            "csi-oracle": CSIOraclePolicy(env),
            "oracle-flight+equal-phases": OracleWithPhases(env, lambda ris, t: np.zeros_like(ris)),
            "aligned-flight+oracle-phases": AlignedFlightOraclePhases(env),
            "oracle+los-phases": LoSPhases(env),
            "oracle+centroid-ramp": RampPhases(env, best=False),
            "oracle+best-ramp": RampPhases(env, best=True),
            "oracle+phases-of-slot-0": held_from_slot_0(env),
            "oracle+phases-one-slot-late": one_slot_late(env),
            "oracle+phases-for-all-users": AllUsersPhases(env),
        }
        # candidates from other episodes of the same node (seed + 1): none has seen the scored ones
        candidates = slot0_phases(env, seed + 1)
        best = -np.inf
        for vector in candidates:
            fixed = np.broadcast_to(vector, candidates.shape).copy()
            value = rollout(env, OracleWithPhases(env, lambda ris, t, f=fixed: f), seed=seed)[
                "mean_rate_kbps"
            ].mean()
            best = max(best, float(value))
        for sigma in NOISE:
            policies[f"oracle+phase-noise-{sigma}"] = noisy(env, sigma, rng)
        for name, policy in policies.items():
            rows.setdefault(name, []).append(float(rollout(env, policy, seed=seed)["mean_rate_kbps"].mean()))
        rows.setdefault("oracle+best-constant-phases", []).append(best)
    oracle = np.mean(rows["csi-oracle"])
    print(f"los=upa, handover=elevation, federation seed {args.seed}, {args.episodes} episodes per node")
    print("| policy | per node (kbps) | mean | share of the oracle |")
    print("|---|---|---:|---:|")
    for name, values in rows.items():
        per_node = ", ".join(f"{v:.1f}" for v in values)
        print(f"| {name} | {per_node} | {np.mean(values):.1f} | {np.mean(values) / oracle:.1%} |")
    result = {
        "seed": args.seed,
        "episodes": args.episodes,
        "env": ENV,
        "rates_kbps": rows,
        "mean_kbps": {name: float(np.mean(v)) for name, v in rows.items()},
        "seconds": round(time.time() - start, 1),
    }
    write(result, args.out)


def write(result: dict, out: str | None) -> None:
    """Print the JSON line; with ``out``, also write it there (a temp file, then a rename)."""
    if out:
        folder = os.path.dirname(os.path.abspath(out))
        os.makedirs(folder, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
        with os.fdopen(fd, "w") as handle:
            json.dump(result, handle, indent=1)
        os.replace(tmp, out)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
