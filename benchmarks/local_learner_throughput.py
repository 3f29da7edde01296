"""FedPG with stock SB3 learners: seconds per federated round with one env copy per node
against ``local_learner_n_envs`` natively batched copies, measured in one run.

The setting of the ``ppo-local`` / ``a2c-local`` runs at the paper budget: 5 hotspots of the
paper's env (M = 120, C = 50, T = 30), ``HybridMlpPolicy`` 1024-512-256, relative thresholds
(0.9, 1.0), 1,950 env steps per node and round, either as one copy of ``n_steps`` = 1,950
(``DummyVecEnv``, the SB3 default) or as 65 copies of ``n_steps`` = 30 (``BatchedVecEnv`` over
one ``SAGINVectorEnv``, the budget's ``learner_envs``); PPO with minibatches of 195 and all 10
epochs: no ``target_kl`` here, so the update cost per round is fixed (the runs' ``target_kl=0.02``
ends a round after its first epoch, which no benchmark can fix in advance).

Prints a table, then one JSON line with the figures. ``--quick`` times A2C only.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np
import torch as th
from stable_baselines3 import A2C, PPO

import sagin_envs
from sb3_fed import FedPG
from sb3_fed.local_learners import flatten_hybrid_federation

NET_ARCH = [1024, 512, 256]
STEPS_PER_ROUND = 1950  # per node: B x T at the paper's mean B = 65, T = 30
N_NODES = 5


def seconds_per_round(learner: type, n_envs: int, rounds: int, seed: int) -> float:
    federation = flatten_hybrid_federation(sagin_envs.make_federation(n_hotspots=N_NODES, seed=seed))
    kwargs = {"n_steps": STEPS_PER_ROUND // n_envs, "learning_rate": 1e-3, "gamma": 0.99}
    if learner is PPO:
        kwargs.update(batch_size=195, n_epochs=10)
    model = FedPG(
        "HybridMlpPolicy",
        federation,
        personalization="adaptive",
        threshold_mode="relative",
        thresholds=(0.9, 1.0),
        master=None,
        local_learner=learner,
        local_learner_kwargs=kwargs,
        local_learner_n_envs=n_envs,
        policy_kwargs={"net_arch": NET_ARCH},
        seed=seed,
        device="cpu",
    )
    per_round = N_NODES * STEPS_PER_ROUND
    model.learn(total_timesteps=per_round)  # warm-up round: allocations and first calls are not timed
    start = time.perf_counter()
    model.learn(total_timesteps=rounds * per_round, reset_num_timesteps=False)
    return (time.perf_counter() - start) / rounds


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--quick", action="store_true", help="A2C only, one timed round each (about a minute)"
    )
    parser.add_argument("--rounds", type=int, default=2, help="timed rounds per setting (default 2)")
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads (default 1, as the runner's workers)"
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    rounds = 1 if args.quick else args.rounds
    learners = [A2C] if args.quick else [A2C, PPO]

    figures: dict[str, object] = {"benchmark": "local_learner_throughput", "quick": args.quick}
    print(
        f"seconds per federated round: {N_NODES} nodes x {STEPS_PER_ROUND} env steps, {NET_ARCH}, {args.threads} thread(s)"
    )
    print(f"{'learner':<8}{'1 copy (s)':>14}{'65 copies (s)':>16}{'speed-up':>11}")
    for learner in learners:
        name = learner.__name__.lower()
        one = seconds_per_round(learner, 1, rounds, args.seed)
        batched = seconds_per_round(learner, 65, rounds, args.seed)
        print(f"{learner.__name__:<8}{one:>14.1f}{batched:>16.1f}{one / batched:>10.2f}x")
        figures.update(
            {
                f"{name}_s_per_round_1_env": one,
                f"{name}_s_per_round_65_envs": batched,
                f"{name}_speedup": one / batched,
            }
        )
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"(mean of {rounds} timed round(s) after one warm-up round; 1-min load {load:.1f})")
    figures.update(
        {
            "rounds": rounds,
            "threads": args.threads,
            "load_average_1min": load,
            "torch": th.__version__,
            "numpy": np.__version__,
            "python": platform.python_version(),
            "cpu_count": os.cpu_count(),
        }
    )
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
