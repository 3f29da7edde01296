"""The main job on its defaults (``make demo``): train FedPG-AP briefly, then show what it learned.

1. Train FedPG-AP (paper network and batch sizes) on the default 5-hotspot federation for a
   short budget of traces, with the shipped ``tuned-beyond-paper`` settings
   (``sb3_fed/hparams/tuned-beyond-paper.yml``, :data:`DEMO_HPARAMS`: options beyond the paper,
   the Cartesian flight, the users' offsets from the UAV in the state, factored credit with a
   per-slot flight baseline, one learned phase vector tied across the elements and a decaying step
   size, with their tuned settings).
2. Validate every node's personalised policy on its own hotspot (fresh environments, paper
   Sec. V.D) beside the random and aligned-hover reference policies.
3. Write ``OUT/demo_training.png`` (total reward per epoch with the reference policies' validated
   total reward as lines, rate over time), an episode of node 0 as ``OUT/demo_episode.gif`` and
   ``OUT/demo_summary.json`` (optionally the model as ``OUT/fedpg_ap.zip``), and print the rates,
   what the run was, and what a paper-budget run reaches.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from sagin_envs.baselines import AlignedHoverPolicy, RandomPolicy
from sagin_envs.files import atomic_path
from sagin_envs.render import save_gif
from sb3_fed.callbacks import EpochData, FedCallback
from sb3_fed.evaluation import ValidationResult, model_policy, validate_federation
from sb3_fed.experiments import hparams as hp
from sb3_fed.experiments.grid import RunSpec
from sb3_fed.experiments.models import build_model, make_run_federation
from sb3_fed.fedpg import FedPG

#: the shipped hyperparameter file the demo trains with (its FedPG-AP entry). At the demo's 4,500
#: traces (seed 0) it validates at several hundred kbps, where the paper's estimator at the stored
#: grid's settings ends below random and ``tuned-factored`` near 60 kbps (docs/tuning.md, "The demo")
DEMO_HPARAMS = "tuned-beyond-paper"
#: docs/results.md, paper budget (30,000 traces), FedPG-AP with the same settings
#: (``results/paper-beyond-offset``), median run of 5 seeds, 100 fresh environments per node,
#: deterministic policies, and the references on the same environments
PAPER_BUDGET_RATES = {"FedPG-AP": 936.0, "random": 6.9, "aligned-hover": 962.2, "CSI oracle": 1034.7}


class EpochRecorder(FedCallback):
    """Keeps (traces, total reward) of every epoch for the training plot."""

    def __init__(self) -> None:
        super().__init__()
        self.traces: list[int] = []
        self.total_reward: list[float] = []

    def _on_epoch_end(self, data: EpochData) -> None:
        self.traces.append(data.num_traces)
        self.total_reward.append(float(data.metrics.get("rollout/total_reward", np.nan)))


def _figure(recorder: EpochRecorder, results: dict[str, ValidationResult], path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 3.8))
    FigureCanvasAgg(fig)
    ax_train, ax_rate = fig.subplots(1, 2)
    ax_train.plot(
        recorder.traces, recorder.total_reward, marker=".", color="tab:red", label="FedPG-AP (sampled)"
    )
    # the references' validated total reward (the sum over the T slots of the rate, as the reward)
    for name, color in (("aligned-hover", "tab:green"), ("random", "tab:gray")):
        if name in results:
            total = float(results[name].rate_over_time.sum())
            ax_train.axhline(total, color=color, linestyle="--", label=f"{name} ({total:.4g})")
    ax_train.set_yscale("log")
    ax_train.legend(fontsize=8)
    ax_train.set_xlabel("traces (local + master)")
    ax_train.set_ylabel("total reward (sum over T of kbps)")
    ax_train.set_title("FedPG-AP training, mean over the 5 nodes", fontsize=10)
    ax_train.grid(alpha=0.3)
    for name, result in results.items():
        curve = result.rate_over_time
        ax_rate.plot(
            np.arange(1, curve.size + 1), curve, marker=".", label=f"{name} ({result.mean_rate:.4g} kbps)"
        )
    ax_rate.set_yscale("log")
    ax_rate.set_xlabel("slot t")
    ax_rate.set_ylabel("mean rate of active users (kbps)")
    ax_rate.set_title("validation on fresh environments, all nodes", fontsize=10)
    ax_rate.grid(alpha=0.3)
    ax_rate.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")


def _episode_frames(model: FedPG, federation: Any, node: int, seed: int) -> list[np.ndarray]:
    env = federation.make_env(node, render_mode="rgb_array")
    obs, _ = env.reset(seed=seed)
    frames = [env.render()]
    truncated = terminated = False
    while not (terminated or truncated):
        action, _ = model.predict(obs, deterministic=True, node=node)
        obs, _, terminated, truncated, _ = env.step(action)
        frames.append(env.render())
    env.close()
    return frames


def run_demo(
    out_dir: str | Path = "out",
    traces: int = 4500,
    seed: int = 0,
    n_hotspots: int = 5,
    eval_runs: int = 20,
    net_arch: Sequence[int] = (1024, 512, 256),
    verbose: bool = True,
    env_kwargs: dict[str, Any] | None = None,
    save_model: bool = False,
) -> dict[str, Any]:
    """Train FedPG-AP briefly and write a figure, a GIF, the model and a summary.

    :param out_dir: folder for the outputs
    :param traces: training budget in traces (the paper's full run is 30,000)
    :param seed: seed of the federation, the training and the validation
    :param n_hotspots: nodes of the federation
    :param eval_runs: fresh environments per node for validation (paper: 100)
    :param net_arch: hidden layers of the policy (paper: 1024-512-256)
    :param verbose: print progress and the results
    :param env_kwargs: env arguments for every hotspot (e.g. smaller ``n_elements``)
    :param save_model: also write the model as ``fedpg_ap.zip`` (about 75 MB at the paper's network)
    :return: the summary written to ``demo_summary.json``
    """
    if isinstance(traces, bool) or not isinstance(traces, int) or traces < 1:
        raise ValueError(f"traces must be a positive integer, got {traces!r}")
    out = Path(out_dir)
    start = time.perf_counter()
    fields = hp.settings_for(hp.load(DEMO_HPARAMS), "paper")["fedpg-ap"]
    spec = RunSpec.from_budget(
        "fedpg-ap",
        "paper",
        **{
            **fields,
            "env_kwargs": {**fields.get("env_kwargs", {}), **(env_kwargs or {})},
            "seed": seed,
            "federation_seed": seed,
            "n_hotspots": n_hotspots,
            "net_arch": tuple(net_arch),
            "total_traces": traces,
        },
    )
    federation = make_run_federation(spec)
    model = build_model(spec, federation)
    recorder = EpochRecorder()
    options = ", ".join(
        f"{key}={value}" for key, value in sorted(spec.env_kwargs.items()) if key in hp.ENV_KEYS
    )
    what = (
        f"FedPG-AP on {n_hotspots} hotspots (federation seed {seed}), {traces:,} traces (paper: 30,000), "
        f"network {'-'.join(map(str, net_arch))}, the settings of --hparams {DEMO_HPARAMS} "
        f"(sb3_fed/hparams/{DEMO_HPARAMS}.yml: {options}, "
        f"{spec.credit} credit, {spec.phase_logits} phases, lr {spec.learning_rate:.2g})"
    )
    if verbose:
        print(f"training {what} ...")
    model.learn(total_traces=traces, callback=recorder)
    train_s = time.perf_counter() - start

    results = {
        "FedPG-AP": validate_federation(
            lambda n: model_policy(model, node=n), federation, eval_runs, seed + 1
        )["all"],
        "aligned-hover": validate_federation(lambda n: AlignedHoverPolicy, federation, eval_runs, seed + 1)[
            "all"
        ],
        "random": validate_federation(lambda n: RandomPolicy, federation, eval_runs, seed + 1)["all"],
    }
    _figure(recorder, results, out / "demo_training.png")
    frames = _episode_frames(model, federation, node=0, seed=seed + 1)
    save_gif(frames, out / "demo_episode.gif")
    if save_model:
        with atomic_path(out / "fedpg_ap.zip") as tmp:
            model.save(tmp)  # SB3 keeps an existing suffix, so this writes the temp file itself

    summary = {
        "run": what,
        "traces": int(model.num_traces),
        "timesteps": int(model.num_timesteps),
        "train_seconds": train_s,
        "first_epoch_total_reward": recorder.total_reward[0] if recorder.total_reward else None,
        "last_epoch_total_reward": recorder.total_reward[-1] if recorder.total_reward else None,
        "validation": {name: result.summary() for name, result in results.items()},
        "paper_budget_reference_kbps": PAPER_BUDGET_RATES,
        "files": ["demo_training.png", "demo_episode.gif", "demo_summary.json"]
        + (["fedpg_ap.zip"] if save_model else []),
    }
    with atomic_path(out / "demo_summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2))
    if verbose:
        print(
            f"trained {model.num_traces} traces in {train_s:.0f} s; mean rate of active users on fresh hotspots:"
        )
        for name, result in results.items():
            print(
                f"  {name:>14}: {result.mean_rate:10.4g} kbps  (CV {result.cv:.3f}, SD {result.sd:.3g} kbps/slot)"
            )
        rates = PAPER_BUDGET_RATES
        print(
            f"this was a short run: {what}. For scale, a paper-budget run with the same settings "
            f"(docs/results.md: 30,000 traces, median run of 5 seeds, 100 fresh environments per node) "
            f"validates FedPG-AP at {rates['FedPG-AP']:g} kbps, against random {rates['random']:g}, "
            f"aligned-hover {rates['aligned-hover']:g} and the CSI oracle {rates['CSI oracle']:g} kbps "
            "(the paper: about 725; the paper's estimator and env, untuned: 95.1)"
        )
        print("wrote " + ", ".join(str(out / name) for name in summary["files"]))
    return summary


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sb3_fed.demo [--out DIR] [--traces N] [--seed S]``."""
    parser = argparse.ArgumentParser(
        prog="python -m sb3_fed.demo",
        # the module docstring without its reST markup: help text is read in a terminal
        description=(__doc__ or "").replace("``", ""),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--out", default="out", help="output folder (default: out)")
    parser.add_argument("--traces", type=int, default=4500, help="training budget in traces (default: 4500)")
    parser.add_argument("--seed", type=int, default=0, help="seed (default: 0)")
    parser.add_argument("--eval-runs", type=int, default=20, help="fresh environments per node (default: 20)")
    parser.add_argument("--save-model", action="store_true", help="also save the model (about 75 MB)")
    args = parser.parse_args(argv)
    run_demo(
        args.out, traces=args.traces, seed=args.seed, eval_runs=args.eval_runs, save_model=args.save_model
    )
    return 0


if __name__ == "__main__":
    gym.logger.min_level = 40
    raise SystemExit(main())
