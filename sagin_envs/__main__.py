"""The ``sagin-envs`` command (also ``python -m sagin_envs``).

Subcommands:

- ``demo``: one rendered episode of the default hotspot -> ``OUT/episode.gif`` and a figure
  ``OUT/rate.png`` of the per-slot mean rate of the three reference policies.
- ``reference-table``: the reference policies' mean rate on the default 5-hotspot
  federation at both link budgets, as a Markdown table and one JSON line.
- ``rollout``: per-episode mean rate of one reference policy on one hotspot.

Run ``sagin-envs COMMAND --help`` for the options of each.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import sagin_envs  # noqa: F401  (registers SAGIN-Hotspot-v0)
from sagin_envs.argtypes import non_negative_int, positive_int
from sagin_envs.baselines import REFERENCE_POLICIES, evaluate_reference_policies, make_policy, rollout
from sagin_envs.config import (
    FLIGHT_MODELS,
    HANDOVERS,
    LINK_BUDGETS,
    LOS_MODELS,
    SAMPLERS,
    SATELLITE_STARTS,
    SystemConfig,
)
from sagin_envs.federation import make_federation
from sagin_envs.files import atomic_path

ENV_ID = "SAGIN-Hotspot-v0"
POLICY_NAMES = tuple(REFERENCE_POLICIES)
_CHOICES = {
    "link_budget": LINK_BUDGETS,
    "los": LOS_MODELS,
    "handover": HANDOVERS,
    "sampler": SAMPLERS,
    "satellite_start": SATELLITE_STARTS,
    "flight": FLIGHT_MODELS,
}
_PROFILE_OPTIONS = {
    "fas_ratio": "probability that a user carries a fluid antenna (default 0.5)",
    "activation_prob": "probability that a user is active in a slot (default 0.8)",
}


def _field_help() -> dict[str, str]:
    """``SystemConfig``'s ``:param name: text`` lines, for the option help."""
    found = re.findall(r":param (\w+): (.*?)(?=\n\s*:param|\Z)", SystemConfig.__doc__ or "", re.S)
    return {name: " ".join(text.replace("``", "").split()).replace("%", "%%") for name, text in found}


def _add_env_options(parser: argparse.ArgumentParser, exclude: Sequence[str] = ()) -> None:
    """One ``--option`` per scalar ``SystemConfig`` field (and the profile shortcuts)."""
    group = parser.add_argument_group("environment options (default: the paper's settings)")
    defaults = SystemConfig()
    described = _field_help()
    for spec in dataclasses.fields(SystemConfig):
        value = getattr(defaults, spec.name)
        if spec.name in exclude or not isinstance(value, int | float | str) or isinstance(value, bool):
            continue
        flag = "--" + spec.name.replace("_", "-")
        text = f"{described.get(spec.name, spec.name)} (default {value})"
        if spec.name in _CHOICES:
            group.add_argument(flag, choices=_CHOICES[spec.name], default=None, help=text)
        else:
            group.add_argument(flag, type=type(value), default=None, metavar="X", help=text)
    for name, text in _PROFILE_OPTIONS.items():
        if name not in exclude:
            group.add_argument(
                "--" + name.replace("_", "-"), type=float, default=None, metavar="P", help=text
            )


def _env_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    names = [*SystemConfig.field_names(), *_PROFILE_OPTIONS]
    return {name: getattr(args, name) for name in names if getattr(args, name, None) is not None}


def _atomic_savefig(fig: Any, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format=path.suffix.lstrip(".") or "png")


def _rate_figure(rates: dict[str, np.ndarray], title: str, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 3.6))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for name, rate in rates.items():
        slots = np.arange(1, len(rate) + 1)
        ax.plot(slots, rate, marker=".", label=f"{name} (mean {np.mean(rate):.4g})")
    ax.set_xlabel("slot t")
    ax.set_ylabel("mean rate of active users (kbps)")
    ax.set_title(title, fontsize=10)
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    _atomic_savefig(fig, path)


def _demo(args: argparse.Namespace) -> int:
    from sagin_envs.render import save_gif

    kwargs = _env_kwargs(args)
    out = Path(args.out)
    env = gym.make(ENV_ID, render_mode="rgb_array", **kwargs)
    shown = rollout(env, make_policy(args.policy, env, seed=args.seed), seed=args.seed, render=True)
    gif = save_gif(shown["frames"], out / "episode.gif", fps=env.metadata.get("render_fps", 4))
    rates = {}
    for name in POLICY_NAMES:
        plain = gym.make(ENV_ID, **kwargs)
        rates[name] = rollout(plain, make_policy(name, plain, seed=args.seed), seed=args.seed)["rate_kbps"]
    budget = env.unwrapped.config.link_budget
    _rate_figure(rates, f"default hotspot, link budget {budget!r}, seed {args.seed}", out / "rate.png")
    print(
        f"policy {args.policy}, link budget {budget}, seed {args.seed}: "
        f"mean rate {shown['mean_rate_kbps']:.4g} kbps over {shown['steps']} slots"
    )
    for name, rate in rates.items():
        print(f"  {name:>14}: {np.mean(rate):.4g} kbps")
    print(f"wrote {gif} ({len(shown['frames'])} frames) and {out / 'rate.png'}")
    return 0


def _reference_table(args: argparse.Namespace) -> int:
    kwargs = _env_kwargs(args)
    numbers: dict[str, Any] = {
        "unit": "kbps",
        "n_hotspots": args.n_hotspots,
        "episodes": args.episodes,
        "seed": args.seed,
        "env": kwargs,
    }
    for budget in LINK_BUDGETS[::-1]:  # paper first
        federation = make_federation(args.n_hotspots, seed=args.seed, link_budget=budget, **kwargs)
        rates = evaluate_reference_policies(federation, episodes=args.episodes, seed=args.seed)
        numbers[budget] = {
            name: {"mean": float(v.mean()), "std_over_hotspots": float(v.std()), "per_hotspot": v.tolist()}
            for name, v in rates.items()
        }
    budgets = LINK_BUDGETS[::-1]
    print(
        f"Mean downlink rate of active users (kbps) on the {args.n_hotspots}-hotspot federation "
        f"(seed {args.seed}), {args.episodes} episodes per hotspot; +- is the std over hotspots.\n"
    )
    print("| policy | " + " | ".join(f"{b} (kbps)" for b in budgets) + " |")
    print("|---|" + "---:|" * len(budgets))
    for name in POLICY_NAMES:
        cells = [
            f"{numbers[b][name]['mean']:.4g} ± {numbers[b][name]['std_over_hotspots']:.2g}" for b in budgets
        ]
        print(f"| {name} | " + " | ".join(cells) + " |")
    print()
    print(json.dumps(numbers))
    return 0


def _rollout(args: argparse.Namespace) -> int:
    env = gym.make(ENV_ID, **_env_kwargs(args))
    means = []
    for episode in range(args.episodes):
        seed = args.seed + episode
        result = rollout(env, make_policy(args.policy, env, seed=seed), seed=seed)
        means.append(result["mean_rate_kbps"])
        print(
            f"episode {episode} (seed {seed}): mean rate {result['mean_rate_kbps']:.4g} kbps, "
            f"total reward {result['total_reward']:.4g}"
        )
    print(f"{args.policy}: {np.mean(means):.4g} ± {np.std(means):.2g} kbps over {args.episodes} episodes")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``sagin-envs``."""
    parser = argparse.ArgumentParser(
        prog="sagin-envs",
        description="SAGIN-Hotspot-v0 environments: demo episode, reference-policy table, rollouts.",
        epilog="Reference policies: " + ", ".join(POLICY_NAMES) + ". See `sagin-envs COMMAND --help`.",
    )
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    demo = commands.add_parser(
        "demo",
        help="render one episode to OUT/episode.gif and plot the reference policies' rates",
        description="Roll out one episode of the default hotspot, write OUT/episode.gif and "
        "OUT/rate.png (per-slot mean rate of the three reference policies), print the mean rate.",
    )
    demo.add_argument(
        "--policy", choices=POLICY_NAMES, default="aligned-hover", help="(default aligned-hover)"
    )
    demo.add_argument("--seed", type=non_negative_int, default=0, help="episode seed (default 0)")
    demo.add_argument("--out", default="out", help="output folder (default out)")
    _add_env_options(demo)
    demo.set_defaults(run=_demo)

    table = commands.add_parser(
        "reference-table",
        help="mean rate of the reference policies on the default federation, both link budgets",
        description="Markdown table of the reference policies' mean rate (kbps) on the default "
        "federation for link_budget='paper' and 'physical', then one JSON line with the numbers.",
    )
    table.add_argument("--episodes", type=positive_int, default=20, help="episodes per hotspot (default 20)")
    table.add_argument(
        "--seed", type=non_negative_int, default=0, help="federation and episode seed (default 0)"
    )
    table.add_argument("--n-hotspots", type=positive_int, default=5, help="hotspots N (default 5)")
    _add_env_options(table, exclude=("link_budget", *_PROFILE_OPTIONS))
    table.set_defaults(run=_reference_table)

    roll = commands.add_parser(
        "rollout",
        help="per-episode mean rate of a reference policy",
        description="Play N episodes (seeds S, S + 1, ...) of one hotspot with a reference policy "
        "and print each episode's mean rate.",
    )
    roll.add_argument("--policy", choices=POLICY_NAMES, required=True, help="reference policy")
    roll.add_argument("--episodes", type=positive_int, default=1, help="number of episodes (default 1)")
    roll.add_argument(
        "--seed", type=non_negative_int, default=0, help="seed of the first episode (default 0)"
    )
    _add_env_options(roll)
    roll.set_defaults(run=_rollout)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sagin-envs``; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except ValueError as error:  # invalid env options, reported like argparse errors
        parser.exit(2, f"{parser.prog} {args.command}: error: {error}\n")


if __name__ == "__main__":
    sys.exit(main())
