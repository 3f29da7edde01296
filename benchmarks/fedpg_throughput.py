"""FedPG training speed at the paper's settings, and against SB3's PPO on the same env and network.

Measured in one run:

1. seconds per 1,000 traces of FedPG-AP at paper settings: 5 nodes, B ~ U[60, 70], b = 32,
   policy 1024-512-256 Tanh, M = 120 RIS elements, C = 50 levels, T = 30 (target: <= 20 s,
   i.e. the paper's 30,000-trace run in <= 10 minutes);
2. env-steps/s of that FedPG run, and of SB3's PPO on the same hotspot env through
   ``FlattenHybridAction`` (Box of 2 + M values) with the same 1024-512-256 Tanh actor (and
   critic), SB3's default PPO settings otherwise (n_steps 2048 over 8 envs, 10 epochs,
   minibatch 64); the ratio FedPG / PPO.

Prints a table, then one JSON line with the figures. ``--quick`` runs shorter budgets.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

import sagin_envs
from sb3_fed import FedPG

NET_ARCH = [1024, 512, 256]


def time_fedpg(total_traces: int, seed: int) -> dict[str, float]:
    federation = sagin_envs.make_federation(n_hotspots=5, seed=seed)
    model = FedPG(
        "HybridMlpPolicy",
        federation,
        personalization="adaptive",
        policy_kwargs={"net_arch": NET_ARCH},
        seed=seed,
    )
    # one warm-up epoch so start-up costs (allocations, first-call overheads) are not timed
    model.learn(total_traces=1)
    traces0, steps0 = model.num_traces, model.num_timesteps
    start = time.perf_counter()
    model.learn(total_traces=total_traces, reset_num_timesteps=False)
    wall = time.perf_counter() - start
    traces, steps = model.num_traces - traces0, model.num_timesteps - steps0
    return {
        "fedpg_traces": traces,
        "fedpg_steps": steps,
        "fedpg_wall_s": wall,
        "fedpg_s_per_1000_traces": wall / traces * 1000.0,
        "fedpg_steps_per_s": steps / wall,
        "fedpg_paper_run_minutes": wall / traces * 30_000 / 60.0,
    }


def time_ppo(total_timesteps: int, seed: int) -> dict[str, float]:
    env = make_vec_env(
        lambda: sagin_envs.FlattenHybridAction(gym.make("SAGIN-Hotspot-v0")), n_envs=8, seed=seed
    )
    policy_kwargs = {"net_arch": {"pi": NET_ARCH, "vf": NET_ARCH}, "activation_fn": th.nn.Tanh}
    model = PPO("MlpPolicy", env, n_steps=256, policy_kwargs=policy_kwargs, seed=seed, device="cpu")
    model.learn(total_timesteps=8 * 256)  # warm-up rollout and update
    start = time.perf_counter()
    model.learn(total_timesteps=total_timesteps, reset_num_timesteps=False)
    wall = time.perf_counter() - start
    steps = model.num_timesteps - 8 * 256
    return {"ppo_steps": steps, "ppo_wall_s": wall, "ppo_steps_per_s": steps / wall}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="shorter budgets (about a minute)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    traces = 400 if args.quick else 1200
    ppo_steps = 4096 if args.quick else 16384

    fed = time_fedpg(traces, args.seed)
    ppo = time_ppo(ppo_steps, args.seed)
    ratio = fed["fedpg_steps_per_s"] / ppo["ppo_steps_per_s"]

    print(
        f"FedPG-AP at paper settings (5 nodes, B~U[60,70], b=32, {NET_ARCH}, M=120, C=50), {args.threads} threads"
    )
    print(f"{'what':<52}{'figure':>14}")
    print(f"{'seconds per 1,000 traces (target <= 20)':<52}{fed['fedpg_s_per_1000_traces']:>14.2f}")
    print(f"{'30,000-trace paper run, minutes (target <= 10)':<52}{fed['fedpg_paper_run_minutes']:>14.2f}")
    print(f"{'FedPG env-steps/s':<52}{fed['fedpg_steps_per_s']:>14,.0f}")
    print(f"{'SB3 PPO env-steps/s (Box-flattened action, same net)':<52}{ppo['ppo_steps_per_s']:>14,.0f}")
    print(f"{'ratio FedPG / PPO':<52}{ratio:>14.2f}")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"(timed {fed['fedpg_traces']} traces and {ppo['ppo_steps']} PPO steps; 1-min load {load:.1f})")
    figures = {
        "benchmark": "fedpg_throughput",
        "quick": args.quick,
        "threads": args.threads,
        **fed,
        **ppo,
        "fedpg_vs_ppo_steps_ratio": ratio,
        "load_average_1min": load,
        "torch": th.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "meets_target": fed["fedpg_s_per_1000_traces"] <= 20.0,
    }
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
