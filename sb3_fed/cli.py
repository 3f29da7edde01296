"""The ``sagin-fed`` command: train, run the paper's experiments, plot its figures, evaluate, render.

Subcommands (``sagin-fed COMMAND --help`` for the options of each):

- ``list``: the experiments, budgets and figures.
- ``train``: one run from flags or a JSON/YAML config, into ``OUT/train/RUN_ID``.
- ``run EXPERIMENT|all``: an experiment of the paper (:data:`~sb3_fed.experiments.grid.EXPERIMENTS`)
  at a budget, in parallel processes (``--backend ray``: as Ray Tune trials, on this machine or a
  Ray cluster); finished runs are skipped, unfinished ones resumed.
- ``plot FIGURE|all``: a paper figure (:data:`~sb3_fed.experiments.figures.FIGURES`) from stored results.
- ``evaluate MODEL``: validation of paper Sec. V.D of a saved model (each node's policy in fresh
  environments of its own hotspot), with the reference policies as bounds.
- ``render MODEL --gif out.gif``: one episode of a node's policy as an animated GIF.
- ``tune``: the hyperparameter study of one method (:mod:`sb3_fed.experiments.tuning`), resumable.
- ``demo``: train FedPG-AP briefly and show what it learned (:func:`sb3_fed.demo.run_demo`).

Exit status: 0 on success, 1 if runs failed (the others are done; rerun to resume), 2 on bad input
(or a missing results folder), 130 on Ctrl-C (one line; ``train`` and ``run`` resume when the same
command runs again).

Start-up: building the parser imports only the experiment names (:mod:`sb3_fed.experiments.grid`,
:mod:`sb3_fed.experiments.backends`); torch, Stable-Baselines3 and matplotlib are imported inside
the command that needs them, so ``sagin-fed --help`` answers at once. Those imports sit in
functions for start-up time only; none of them breaks an import cycle.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shlex
import shutil
import sys
import textwrap
from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path
from statistics import fmean
from typing import Any

from sagin_envs.argtypes import at_least_two, non_negative_int, positive_int
from sagin_envs.config import FLIGHT_MODELS, HANDOVERS, LOS_MODELS, OBSERVATIONS
from sb3_fed.common.constants import THRESHOLD_MODES
from sb3_fed.experiments.backends import BACKENDS
from sb3_fed.experiments.grid import (
    BUDGETS,
    CREDITS,
    EXPERIMENTS,
    FIGURE_INDEX,
    METHODS,
    PHASE_LOGITS,
    RunSpec,
    get_budget,
    get_experiment,
)

PROG = "sagin-fed"


class CliError(Exception):
    """Bad input found after parsing (reported as ``sagin-fed COMMAND: error: ...``, status 2)."""


def _env_pair(text: str) -> tuple[str, Any]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (e.g. n_users=5), got {text!r}")
    try:
        parsed = json.loads(value)
    except json.JSONDecodeError:
        parsed = value  # a bare string such as link_budget=physical
    return key.replace("-", "_"), parsed


def _names(values: Sequence[str]) -> str:
    return ", ".join(values)


# --- list ----------------------------------------------------------------------------------


def table(rows: Sequence[Sequence[str]], width: int | None = None, indent: int = 2) -> str:
    """Rows as aligned columns, the last column wrapped to ``width`` (default: the terminal's).

    Each column but the last is as wide as its longest cell plus two spaces, so no cell runs into
    the next; the last column wraps with a hanging indent under itself. On a terminal too narrow
    for that (under 20 characters left for the last column) it goes on the lines below its row.

    :param rows: the cells, row by row (every row has the same number of cells)
    :param width: the line width in characters (default: the terminal's, at least 40)
    :param indent: spaces before every row
    """
    if not rows:
        return ""
    width = max(40, shutil.get_terminal_size((100, 24)).columns if width is None else width)
    widths = [max(len(row[i]) for row in rows) + 2 for i in range(len(rows[0]) - 1)]
    lead = indent + sum(widths)
    below = width - lead < 20
    lines = []
    for row in rows:
        head = " " * indent + "".join(cell.ljust(w) for cell, w in zip(row[:-1], widths))
        if below:
            lines.append(head.rstrip())
            lines += textwrap.wrap(
                row[-1], width, initial_indent=" " * (indent + 4), subsequent_indent=" " * (indent + 4)
            )
            continue
        wrapped = textwrap.wrap(row[-1], width - lead) or [""]
        lines.append(head + wrapped[0])
        lines += [" " * lead + line for line in wrapped[1:]]
    return "\n".join(lines)


def _cmd_list(args: argparse.Namespace) -> int:
    sections = (
        (
            f"experiments ({PROG} run NAME):",
            [(n, ", ".join(e.figures), e.title) for n, e in EXPERIMENTS.items()],
        ),
        ("budgets (--budget NAME):", [(n, b.description) for n, b in BUDGETS.items()]),
        (
            f"figures ({PROG} plot NAME):",
            [(n, f"{paper} [{experiment}]") for n, (paper, experiment) in FIGURE_INDEX.items()],
        ),
        (f"methods ({PROG} train --method NAME):", [(n, label) for n, (label, _) in METHODS.items()]),
    )
    for title, rows in sections:
        print(title)
        print(table(rows))
    return 0


# --- train ---------------------------------------------------------------------------------


def _read_config(path: str) -> dict[str, Any]:
    file = Path(path)
    if not file.exists():
        raise CliError(f"config file {path} does not exist")
    text = file.read_text()
    if file.suffix.lower() in (".yaml", ".yml"):
        try:
            import yaml
        except ImportError:
            raise CliError(
                f"reading {path} needs pyyaml (pip install pyyaml); or give the config as JSON"
            ) from None
        data = yaml.safe_load(text)
    else:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as error:
            raise CliError(f"{path} is not valid JSON: {error}") from None
    if not isinstance(data, dict):
        raise CliError(f"{path} must hold a mapping of run settings, got {type(data).__name__}")
    return data.get("spec", data) if "config_hash" in data else data  # a run folder's config.json


def _train_spec(args: argparse.Namespace) -> Any:
    values = _read_config(args.config) if args.config else {}
    flags = {
        "method": args.method,
        "seed": args.seed,
        "total_traces": args.traces,
        "thresholds": tuple(args.thresholds) if args.thresholds else None,
        "threshold_mode": args.threshold_mode,
        "e0": args.e0,
        "n_hotspots": args.n_hotspots,
        "federation_seed": args.federation_seed,
        "net_arch": tuple(args.net_arch) if args.net_arch else None,
        "local_batch": tuple(args.local_batch) if args.local_batch else None,
        "master_batch": args.master_batch,
        "learning_rate": args.learning_rate,
        "gamma": args.gamma,
        "checkpoint_every": args.checkpoint_every,
    }
    values.update({key: value for key, value in flags.items() if value is not None})
    if args.env:
        values["env_kwargs"] = {**values.get("env_kwargs", {}), **dict(args.env)}
    budget = args.budget or values.pop("budget", "paper")
    values.pop("budget", None)
    method = values.pop("method", "fedpg-ap")
    values.setdefault("experiment", "train")
    if args.head is not None:
        values["output_activation"] = None if args.head == "linear" else args.head
    if args.credit is not None:
        values["credit"] = args.credit
    settings, args.hparams_note = _hparams_settings(args, budget, [method])
    values = {**settings.get(method, {}), **values}
    try:
        return RunSpec.from_budget(method, budget, **values)
    except TypeError as error:  # an unknown key of the config file
        valid = [f.name for f in fields(RunSpec)]
        raise CliError(f"{error}; valid settings: {_names(valid)}") from None


def _hparams_settings(
    args: argparse.Namespace, budget: str, methods: Sequence[str]
) -> tuple[dict[str, dict[str, Any]], str]:
    """Method -> RunSpec fields of ``--hparams`` at ``budget``, and a line saying what was used.

    Default: the shipped tuned file for the requested credit (``tuned``, ``tuned-factored``,
    ``tuned-beyond-paper``);
    a budget or method it has no entry for keeps the budget's settings.
    """
    from sb3_fed.experiments import hparams as hp  # deferred with yaml (start-up time)

    name = args.hparams or hp.default_name(args.credit)
    entries = hp.load(name)
    settings = hp.settings_for(entries, budget)
    used = [m for m in methods if m in settings]
    where = f"{hp.resolve_path(name)} [{hp.env_key(budget)}]"
    if not used:
        note = (
            f"hyperparameters: the budget's ({name} has no entry for {', '.join(methods)} at budget {budget})"
        )
    else:
        note = f"hyperparameters: {name} ({where}: {', '.join(used)})"
    return settings, note


def _cmd_train(args: argparse.Namespace) -> int:
    from sb3_fed.experiments.training import run_one  # deferred: torch and SB3 (start-up time)

    spec = _train_spec(args)
    run_dir = Path(args.out) / spec.experiment / spec.run_id
    print(args.hparams_note)
    print(
        f"{spec.run_id}: {spec.method_label}, {spec.total_traces:,} traces, config {spec.config_hash()} -> {run_dir}"
    )
    result = run_one(spec, run_dir, progress=not args.no_progress, verbose=args.verbose)
    print(
        f"{result.status}: {result.epochs} epochs, {result.traces:,} traces, final total reward "
        f"{result.final_total_reward:.4g}, {result.wall_time_s:.1f} s; model {run_dir / 'model.zip'}"
    )
    return 0


# --- run -----------------------------------------------------------------------------------


def _print_results(name: str, results: Sequence[Any], out: str, threshold_mode: str | None) -> None:
    from sb3_fed.experiments.results import experiment_dir  # deferred with every results import

    experiment = get_experiment(name)
    counts: dict[str, int] = {}
    for result in results:
        counts[result.status] = counts.get(result.status, 0) + 1
    runs = ", ".join(f"{n} {status}" for status, n in counts.items())
    folder = experiment_dir(out, name, threshold_mode)
    if experiment.kind == "validation":
        seeds = "every seed" if (folder / "seeds.csv").exists() else "not every seed (no models)"
        print(f"{name}: runs of {experiment.source}: {runs}; median runs and {seeds} validated -> {folder}")
    elif experiment.kind == "system":
        print(f"{name}: env statistics -> {folder}")
    else:
        print(f"{name}: {runs} -> {folder}")


def _check_backend(args: argparse.Namespace) -> None:
    """Refuse flags that do not fit ``--backend`` before any work starts."""
    if args.backend != "ray" and args.address is not None:
        raise CliError("--address is the Ray cluster to join: it needs --backend ray")
    if args.backend == "ray" and args.workers is not None:
        raise CliError(
            "--workers applies to --backend local; with --backend ray every run is a trial of 1 CPU and Ray "
            "runs as many at once as it has CPUs (for fewer: `ray start --head --num-cpus N`, then "
            "--backend ray --address auto)"
        )


def _enter_ray(stack: contextlib.ExitStack, args: argparse.Namespace) -> None:
    """One Ray session for every experiment of the command (``run all`` connects once)."""
    from sb3_fed.distributed.ray_tune import RayUnavailable, ray_session

    try:
        stack.enter_context(ray_session(args.address, log_to_driver=not args.no_progress))
    except RayUnavailable as error:
        raise CliError(str(error)) from None
    except ConnectionError as error:  # no Ray cluster at --address
        raise CliError(f"cannot join the Ray cluster at --address {args.address}: {error}") from None


def _cmd_run(args: argparse.Namespace) -> int:
    import torch  # deferred with the runner: torch and SB3 (start-up time)

    from sb3_fed.experiments import hparams as hp
    from sb3_fed.experiments.runner import run_all, run_experiment

    torch.set_num_threads(1)
    names = list(EXPERIMENTS) if args.experiment == "all" else [args.experiment]
    methods = sorted(
        {g.method for n in names for e in [get_experiment(n)] for g in get_experiment(e.source or n).groups}
    )
    settings, note = _hparams_settings(args, args.budget, methods)
    settings = hp.with_flags(settings, methods, args.head, args.credit)
    print(note)
    common = dict(
        settings=settings,
        budget=args.budget,
        seeds=args.seeds,
        out=args.out,
        workers=args.workers or 1,
        threshold_mode=args.threshold_mode,
        progress=not args.no_progress,
        backend=args.backend,
        address=args.address,
    )
    _check_backend(args)
    if args.groups is not None and args.experiment == "all":
        raise SystemExit(f"{PROG} run: --groups selects groups of one experiment, not of 'all'")
    with contextlib.ExitStack() as stack:
        if args.backend == "ray":
            _enter_ray(stack, args)
        if args.experiment == "all":
            for name, results in run_all(**common).items():
                _print_results(name, results, args.out, args.threshold_mode)
        else:
            results = run_experiment(args.experiment, groups=args.groups, **common)
            _print_results(args.experiment, results, args.out, args.threshold_mode)
    print(f"results in {args.out}; plot with `{PROG} plot FIGURE --results {args.out}`")
    return 0


# --- tune ----------------------------------------------------------------------------------


def _tune_config(args: argparse.Namespace) -> Any:
    """The StudyConfig that ``sagin-fed tune``'s flags name."""
    from sb3_fed.experiments.tuning import StudyConfig  # deferred: optuna, torch

    learner = "local_learner" in METHODS[args.method][1]
    return StudyConfig(
        method=args.method,
        budget=args.budget,
        head=None if learner else args.head,
        credit=None if learner else args.credit,
        flight=args.flight,
        observation=args.observation,
        offset_scale=args.offset_scale,
        los=args.los,
        handover=args.handover,
        phase_logits=args.phase_logits,
        lr_floor=args.lr_floor,
        element_lr_scale=args.element_lr_scale,
        seeds=tuple(args.seeds),
        n_trials=args.trials,
        eval_every=args.eval_every,
        eval_runs=args.eval_runs,
        final_eval_runs=args.final_eval_runs,
        n_startup_trials=args.startup_trials,
        prune_share=args.prune_share,
    )


def _cmd_tune(args: argparse.Namespace) -> int:
    from sb3_fed.experiments.tuning import StudyInUseError  # deferred: optuna, torch

    try:
        return _run_tune(args)
    except StudyInUseError as error:
        raise CliError(str(error)) from None


def _run_tune(args: argparse.Namespace) -> int:
    from sb3_fed.experiments.tuning import run_study, run_study_ray

    config = _tune_config(args)
    if args.backend == "ray":
        if args.workers != 1 or args.storage or args.baseline:
            raise CliError(
                "--workers, --storage and --baseline apply to --backend local (Ray runs a trial per CPU)"
            )
        summary = run_study_ray(config, args.out, args.address)
    else:
        if args.address is not None:
            raise CliError("--address is the Ray cluster to join: it needs --backend ray")
        summary = run_study(config, args.out, args.storage, args.workers, args.into, baseline=args.baseline)
    best = summary.get("best_value_kbps")
    if best is None:
        print(f"{config.name}: no trial completed yet")
    else:
        print(
            f"{config.name}: best {best:.4g} kbps {summary['best_settings']} -> "
            f"{summary.get('hparams_file', Path(args.out) / config.name / 'best.yml')}"
        )
    return 0


# --- plot ----------------------------------------------------------------------------------


def _cmd_plot(args: argparse.Namespace) -> int:
    results = Path(args.results)
    if not results.is_dir():
        raise CliError(
            f"results folder {args.results} does not exist; run `{PROG} run EXPERIMENT --out {args.results}` "
            f"first (`{PROG} list` names the experiments)"
        )
    from sb3_fed.experiments.figures import FIGURES, plot_figure, save_figure  # deferred: matplotlib

    names = list(FIGURES) if args.figure == "all" else [args.figure]
    out = Path(args.out) if args.out else Path(args.results) / "figures"
    single_file = args.figure != "all" and args.out is not None and Path(args.out).suffix != ""
    missing = []
    for name in names:
        try:
            fig = plot_figure(name, args.results, threshold_mode=args.threshold_mode)
        except FileNotFoundError as error:
            if args.figure != "all":
                raise
            missing.append(f"{name}: {error}")
            continue
        path = out if single_file else out / f"{name}.{args.format}"
        save_figure(fig, path, dpi=args.dpi)
        print(f"{name}: {FIGURES[name].paper} -> {path}")
    for line in missing:
        print(f"skipped {line}", file=sys.stderr)
    if len(missing) == len(names):
        raise CliError(f"no figure could be drawn: {args.results} holds no results of any experiment")
    return 0


# --- evaluate / render -----------------------------------------------------------------------


def _model_and_spec(args: argparse.Namespace) -> tuple[Any, Any, Path]:
    """Load MODEL (a model zip or a run folder) and its RunSpec (config.json beside it, or flags)."""
    from sb3_fed.experiments.models import missing_model_hint, model_class  # deferred: torch and SB3
    from sb3_fed.experiments.results import CONFIG_FILE, MODEL_FILE, read_run_config

    path = Path(args.model)
    if path.is_dir():
        if not (path / MODEL_FILE).exists() and (path / CONFIG_FILE).exists():
            raise CliError(
                f"run folder {args.model} has no {MODEL_FILE}: {missing_model_hint(read_run_config(path))}"
            )
        path = path / MODEL_FILE
    if not path.exists() and path.with_suffix(".zip").exists():
        path = path.with_suffix(".zip")
    if not path.exists():
        raise CliError(f"model {args.model} does not exist (give a model .zip or a run folder)")
    if (path.parent / CONFIG_FILE).exists():
        spec = read_run_config(path.parent)
    else:
        budget = get_budget(args.budget)
        spec = RunSpec.from_budget(
            args.method,
            budget,
            n_hotspots=args.n_hotspots or budget.n_hotspots,
            federation_seed=args.federation_seed,
            env_kwargs={**budget.env_kwargs, **dict(args.env or [])},
        )
    model = model_class(spec.method).load(path, device="cpu")
    return model, spec, path


def _model_and_federation(args: argparse.Namespace) -> tuple[Any, Any, Path, Any]:
    """The model, its run's spec and path, and the federation it was trained on (same N)."""
    from sb3_fed.experiments.models import make_run_federation

    model, spec, path = _model_and_spec(args)
    federation = make_run_federation(spec)
    if model.n_nodes != federation.n_nodes:
        raise CliError(
            f"the model has {model.n_nodes} nodes, the federation {federation.n_nodes}: pass --n-hotspots"
        )
    return model, spec, path, federation


def _cmd_evaluate(args: argparse.Namespace) -> int:
    # deferred: torch and SB3 (start-up time)
    from sagin_envs.baselines import REFERENCE_POLICIES
    from sagin_envs.files import atomic_path
    from sb3_fed.evaluation import model_policy, validate_federation

    model, spec, path, federation = _model_and_federation(args)
    rows: dict[str, dict[str, Any]] = {}
    results = validate_federation(
        lambda n: model_policy(model, node=n), federation, n_runs=args.runs, seed=args.seed
    )
    rows[spec.method] = {node: r.summary() for node, r in results.items()}
    if args.references:
        for name, cls in REFERENCE_POLICIES.items():
            ref = validate_federation(lambda n, cls=cls: cls, federation, n_runs=args.runs, seed=args.seed)
            rows[name] = {node: r.summary() for node, r in ref.items()}
    print(f"{path}: {spec.method_label}, {args.runs} fresh environments per node, seed {args.seed}")
    print("| policy | node | mean rate (kbps) | CV | SD (kbps/slot) |\n|---|---|---|---|---|")
    for policy, nodes in rows.items():
        for node, summary in nodes.items():
            print(
                f"| {policy} | {node} | {summary['mean_rate_kbps']:.4g} | {summary['cv']:.3g} | {summary['sd']:.3g} |"
            )
    if args.json:
        with atomic_path(args.json) as tmp:
            tmp.write_text(
                json.dumps(
                    {"model": str(path), "runs": args.runs, "seed": args.seed, "results": rows}, indent=2
                )
            )
        print(f"wrote {args.json}")
    return 0


def _cmd_decompose(args: argparse.Namespace) -> int:
    # deferred: torch and SB3 (start-up time)
    from sagin_envs.files import atomic_path
    from sb3_fed.decomposition import ROWS, decompose_federation
    from sb3_fed.evaluation import model_policy

    model, spec, path, federation = _model_and_federation(args)
    nodes = decompose_federation(
        lambda n: model_policy(model, node=n), federation, n_runs=args.runs, seed=args.seed
    )
    names = [name for name, *_ in ROWS]
    print(
        f"{path}: {spec.method_label}, deterministic, {args.runs} fresh environments per node, seed {args.seed}; "
        "mean rate (kbps) with each half of the action from the policy or from aligned-hover"
    )
    print(
        "| node | "
        + " | ".join(names)
        + " | phase coherence | phase spread | flight spread | distance to users, last slot: learned / aligned (m) |"
    )
    print("|---" * (len(names) + 5) + "|")
    for n, node in enumerate(nodes):
        rates = " | ".join(f"{node.rates_kbps[name]:.4g}" for name in names)
        distance = node.distance_m
        print(
            f"| {n} | {rates} | {node.coherence:.3f} | {node.phase_spread:.3f} | {node.flight_spread:.3f} | "
            f"{distance['learned'][-1]:.0f} / {distance['aligned-hover'][-1]:.0f} |"
        )
    means = " | ".join(f"{fmean(node.rates_kbps[name] for node in nodes):.4g}" for name in names)
    spreads = " | ".join(
        f"{fmean(getattr(node, name) for node in nodes):.3f}"
        for name in ("coherence", "phase_spread", "flight_spread")
    )
    print(f"| mean | {means} | {spreads} | |")
    if args.json:
        record = {
            "model": str(path),
            "runs": args.runs,
            "seed": args.seed,
            "nodes": [node.summary() for node in nodes],
            "distance_m": [{k: v.tolist() for k, v in node.distance_m.items()} for node in nodes],
        }
        with atomic_path(args.json) as tmp:
            tmp.write_text(json.dumps(record, indent=2))
        print(f"wrote {args.json}")
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    # deferred: torch, SB3 and matplotlib (start-up time)
    from sagin_envs.baselines import rollout
    from sagin_envs.render import save_gif
    from sb3_fed.experiments.models import make_run_federation

    model, spec, path = _model_and_spec(args)
    federation = make_run_federation(spec)
    if not 0 <= args.node < federation.n_nodes:
        raise CliError(f"--node must be in [0, {federation.n_nodes - 1}], got {args.node}")
    env = federation.make_env(args.node, render_mode="rgb_array")

    def policy(obs: Any, info: Any) -> Any:
        return model.predict(obs, deterministic=True, node=args.node)[0]

    episode = rollout(env, policy, seed=args.seed, render=True)
    gif = save_gif(episode["frames"], args.gif, fps=args.fps)
    env.close()
    print(
        f"node {args.node} of {path}: mean rate {episode['mean_rate_kbps']:.4g} kbps over {episode['steps']} slots; "
        f"wrote {gif} ({len(episode['frames'])} frames)"
    )
    return 0


# --- demo ----------------------------------------------------------------------------------


def _cmd_demo(args: argparse.Namespace) -> int:
    from sb3_fed.demo import run_demo  # deferred: torch, SB3 and matplotlib (start-up time)

    kwargs: dict[str, Any] = dict(
        traces=args.traces,
        seed=args.seed,
        n_hotspots=args.n_hotspots,
        eval_runs=args.eval_runs,
        verbose=not args.quiet,
        save_model=args.save_model,
    )
    if args.net_arch:
        kwargs["net_arch"] = tuple(args.net_arch)
    if args.env:
        kwargs["env_kwargs"] = dict(args.env)
    run_demo(args.out, **kwargs)
    return 0


# --- the parser ----------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``sagin-fed`` (imports no torch, SB3 or matplotlib)."""
    formatter = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(
        prog=PROG,
        formatter_class=formatter,
        description="Federated, personalised policy gradients (FedPG-AP) on SAGIN hotspots: train, "
        "reproduce the paper's experiments (Sec. V) and figures, evaluate and render models.",
        epilog="examples:\n"
        f"  {PROG} run all --budget quick --out results --workers 2\n"
        f"  {PROG} run thresholds --budget quick --backend ray [--address auto]\n"
        f"  {PROG} plot all --results results\n"
        f"  {PROG} train --method fedpg-ap --budget quick --seed 0 --out results\n"
        f"  {PROG} evaluate results/training_comparison/fedpg-ap_seed0 --references\n"
        f"  {PROG} render results/training_comparison/fedpg-ap_seed0 --gif node0.gif\n"
        f"run `{PROG} COMMAND --help` for the options of each command, `{PROG} list` for the names.",
    )
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    budgets_help = "; ".join(f"{name}: {b.description}" for name, b in BUDGETS.items())
    hparams_help = (
        "hyperparameter file: a shipped one (tuned, tuned-factored, tuned-beyond-paper, untuned) or a YAML "
        "path (env key -> method -> settings, docs/tuning.md). Default: tuned (tuned-beyond-paper with --credit "
        "factored-slot, tuned-factored with --credit "
        "factored) where it has an entry for the budget and method, else the budget's settings; untuned: "
        "the stored grid's settings (linear head, the budget's learning rate)"
    )
    head_help = (
        "head of the RIS logits (native methods): sigmoid (the paper's, Sec. V.A) or linear (the stored "
        "grid's); default: the --hparams file's, else linear"
    )
    credit_help = (
        "credit of the action's parts (native methods): joint (the paper's GPOMDP estimator), factored "
        "(each slot's phases on that slot's reward, beyond the paper) or factored-slot (the same, and the "
        "flight's reward-to-go baselined per slot instead of per trace; docs/modules/credit.md)"
    )

    def add_hparams(sub: argparse.ArgumentParser) -> None:
        sub.add_argument("--hparams", metavar="NAME|PATH", help=hparams_help)
        sub.add_argument("--head", choices=("sigmoid", "linear"), help=head_help)
        sub.add_argument("--credit", choices=CREDITS, help=credit_help)

    threshold_help = (
        "absolute (the paper's thresholds, default) or relative (multiples of the epoch's median gradient "
        "distance; the paper's pairs mapped by r = 0.9 + 0.2 (a - 2.5), results in EXPERIMENT-relative/). "
        "At our gradient scale the paper's absolute thresholds always trigger (see FedPG's docstring)."
    )

    listing = commands.add_parser(
        "list", help="list the experiments, budgets, figures and methods", description="List the names."
    )
    listing.set_defaults(run=_cmd_list)

    train = commands.add_parser(
        "train",
        help="train one run from flags or a JSON/YAML config",
        formatter_class=formatter,
        description="Train one run into OUT/train/RUN_ID/ (config.json, metrics.csv, model.zip, DONE). "
        "Settings: the budget's (--budget, else the config file's 'budget', else paper), replaced by "
        "the --config file's (JSON; YAML with pyyaml installed; a run folder's config.json works too), "
        "then by the flags. Rerunning the same command resumes an "
        "interrupted run from its last checkpoint and skips a finished one.",
    )
    train.add_argument("--config", help="JSON or YAML file of run settings (RunSpec fields)")
    train.add_argument("--method", choices=list(METHODS), help="method (default fedpg-ap)")
    train.add_argument(
        "--budget",
        choices=list(BUDGETS),
        help=f"base settings (default: the config file's, else paper). {budgets_help}",
    )
    train.add_argument("--seed", type=non_negative_int, help="training seed (default 0)")
    train.add_argument(
        "--traces", type=positive_int, help="budget in traces, local and master (default: the budget's)"
    )
    train.add_argument(
        "--thresholds",
        type=float,
        nargs=2,
        metavar=("CLOSE", "FAR"),
        help="sigma_close sigma_far (default 2.5 3.0)",
    )
    train.add_argument("--threshold-mode", choices=THRESHOLD_MODES, help=threshold_help)
    train.add_argument("--e0", type=non_negative_int, help="initial partition e0 (default 1)")
    train.add_argument("--n-hotspots", type=positive_int, help="hotspots / local nodes N")
    train.add_argument(
        "--federation-seed", type=non_negative_int, help="seed of the hotspot profiles (default 0)"
    )
    train.add_argument("--net-arch", type=positive_int, nargs="+", metavar="UNITS", help="hidden layers")
    train.add_argument(
        "--local-batch", type=positive_int, nargs=2, metavar=("LOW", "HIGH"), help="B ~ U[LOW, HIGH]"
    )
    train.add_argument("--master-batch", type=positive_int, help="b, traces per master step")
    train.add_argument("--learning-rate", type=float, help="step size of master and nodes (Adam)")
    train.add_argument("--gamma", type=float, help="discount factor (default 0.99)")
    train.add_argument("--checkpoint-every", type=positive_int, help="epochs between checkpoints")
    train.add_argument(
        "--env",
        type=_env_pair,
        action="append",
        metavar="KEY=VALUE",
        help="env setting (SystemConfig field), repeatable",
    )
    add_hparams(train)
    train.add_argument("--out", default="results", help="results folder (default results)")
    train.add_argument("--verbose", type=int, default=0, help="1: print SB3's log table every epoch")
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.set_defaults(run=_cmd_train)

    run = commands.add_parser(
        "run",
        help="run an experiment of the paper (or all), resumable, in parallel",
        formatter_class=formatter,
        description="Run EXPERIMENT's runs into OUT/EXPERIMENT/RUN_ID/. Finished runs are skipped, "
        "unfinished ones resume from their last checkpoint and end exactly as an uninterrupted run; "
        "a folder of another config version, budget or threshold mode is refused. 'validation' "
        "first runs training_comparison, then validates its median runs; 'system_model' computes "
        "env statistics. --backend ray runs the training runs as Ray Tune trials (on this machine, or a "
        "cluster with --address); validation and system-model statistics stay in this process."
        "\n\nexperiments:\n"
        + "\n".join(f"  {n:<20} {', '.join(e.figures):<22} {e.title}" for n, e in EXPERIMENTS.items())
        + "\n  all                  every experiment",
    )
    run.add_argument(
        "experiment",
        choices=[*EXPERIMENTS, "all"],
        metavar="EXPERIMENT",
        help=f"one of: {_names([*EXPERIMENTS, 'all'])}",
    )
    run.add_argument(
        "--budget", choices=list(BUDGETS), default="quick", help=f"(default quick). {budgets_help}"
    )
    run.add_argument(
        "--seeds", type=positive_int, help="seeds 0 .. N-1 per group (default: the budget's, paper 5)"
    )
    run.add_argument("--out", default="results", help="results folder (default results)")
    run.add_argument(
        "--groups",
        nargs="+",
        metavar="PATTERN",
        help="run only the groups whose ids match these shell patterns, the first pattern's first, e.g. "
        "'sagin-sign_flip-*' 'sagin-none-mean' (a pattern that matches none lists the ids); default: every group",
    )
    run.add_argument(
        "--workers",
        type=positive_int,
        help="--backend local: parallel processes, one torch thread each (default 1); "
        "not with --backend ray (Ray runs as many trials at once as it has CPUs)",
    )
    run.add_argument(
        "--backend",
        choices=list(BACKENDS),
        default="local",
        help="local (default): the runs in this process, or in --workers processes, no services; "
        "ray: one Ray Tune trial per run, 1 CPU and one torch thread each, checkpoints reported to Tune, "
        'an errored sweep restored by rerunning the command (needs pip install -e ".[ray]"; '
        "docs/distributed/ray.md). Same results folder and numbers either way",
    )
    run.add_argument(
        "--address",
        metavar="ADDR",
        help="--backend ray: the Ray cluster to join: auto (the one `ray start` runs on this machine) or "
        "HEAD:6379; default: start a local Ray on all cores for this command. On a cluster, --out "
        "must be a folder shared by every node at the same path",
    )
    run.add_argument(
        "--threshold-mode",
        choices=THRESHOLD_MODES,
        help=threshold_help.replace("thresholds, default)", "thresholds)")
        + " Default: the experiment's own, relative for local_learners, absolute for the others.",
    )
    add_hparams(run)
    run.add_argument("--no-progress", action="store_true", help="no progress bars")
    run.set_defaults(run=_cmd_run)

    tune = commands.add_parser(
        "tune",
        help="hyperparameter study of one method (Optuna TPE, pruned on whole seeds), resumable",
        formatter_class=formatter,
        description="Tune METHOD with one head and one credit on the tuning seeds (docs/tuning.md): each "
        "trial trains one run per seed, validated deterministic every --eval-every traces on --eval-runs "
        "fresh environments per node; its value is the mean over seeds of the final validated rate (kbps). "
        "After each seed but the last, a trial whose mean final rate so far is below --prune-share times the "
        "best trial's over the same seeds is pruned. The study is stored in SQLite (OUT/STUDY/study.db): "
        "rerunning the same command resumes it. The best settings go to OUT/STUDY/best.yml and are merged "
        "into --into, which `--hparams PATH` reads. Seeds below 100 (the evaluation grid's) are refused.",
    )
    tune.add_argument("--method", choices=list(METHODS), required=True, help="the method to tune")
    tune.add_argument(
        "--budget", choices=list(BUDGETS), default="paper", help="problem size of the trials (default paper)"
    )
    tune.add_argument("--head", choices=("sigmoid", "linear"), default="sigmoid", help=head_help)
    tune.add_argument("--credit", choices=CREDITS, default="joint", help=credit_help)
    tune.add_argument(
        "--flight",
        choices=FLIGHT_MODELS,
        default="polar",
        help="the env's flight action: polar (the paper's yaw and distance, default), cartesian (a step "
        "v_max (2 f - 1)) or waypoint (a target point the UAV flies to), both beyond the paper; docs/envs.md",
    )
    tune.add_argument(
        "--observation",
        choices=OBSERVATIONS,
        default="paper",
        help="what the env's state holds: paper (default) or relative (then every active user's offset from "
        "the UAV, beyond the paper; docs/envs.md)",
    )
    tune.add_argument(
        "--offset-scale",
        type=float,
        default=None,
        metavar="L",
        help="with --observation relative: read the users' offsets on L metres, d / max(L, |d|) (beyond the "
        "paper; default: the hotspot's half-widths per axis; docs/envs.md). Fixed for the study, not searched",
    )
    tune.add_argument(
        "--los",
        choices=LOS_MODELS,
        default="ones",
        help="the env's line of sight: ones (the paper's, default) or upa (steering vectors of a planar RIS, "
        "beyond the paper; docs/envs.md). Fixed for the study, not searched",
    )
    tune.add_argument(
        "--handover",
        choices=HANDOVERS,
        default="paper",
        help="the satellite handover: paper (default) or elevation (the highest satellite; docs/envs.md)",
    )
    tune.add_argument(
        "--baseline",
        metavar="PATH",
        help="a hyperparameter file whose entry for the method (with the study's head, credit, flight, "
        "observation and phase logits) a new study tries first, before the shipped defaults; e.g. an earlier study's best.yml",
    )
    tune.add_argument(
        "--phase-logits",
        choices=PHASE_LOGITS,
        default="state",
        help="the RIS phase logits (every method): state (head outputs, the paper's network, default), "
        "constant (one learned vector with its own step size, searched) or tied (that vector as a row "
        "shared by the elements plus their offsets; docs/modules/fedpg.md)",
    )
    tune.add_argument(
        "--lr-floor",
        type=float,
        default=1.0,
        help="native methods: every trial's step sizes decay linearly to this multiple over the run, "
        "in (0, 1]; 1 (default) keeps them constant. Fixed for the study, not searched",
    )
    tune.add_argument(
        "--element-lr-scale",
        type=float,
        default=1.0,
        metavar="K",
        help="with --phase-logits tied: the element offsets step at K times the phase step, in (0, 1] (beyond "
        "the paper; default 1; docs/modules/fedpg.md). Fixed for the study, not searched",
    )
    tune.add_argument(
        "--trials", type=positive_int, default=16, help="trials to finish (default 16, every method)"
    )
    tune.add_argument(
        "--seeds",
        type=non_negative_int,
        nargs="+",
        default=[100, 101, 102],
        help="tuning seeds (default 100 101 102)",
    )
    tune.add_argument(
        "--eval-every", type=positive_int, help="traces between validations (default: budget / 6)"
    )
    tune.add_argument(
        "--eval-runs", type=positive_int, default=4, help="fresh envs per node per validation (4)"
    )
    tune.add_argument(
        "--final-eval-runs", type=positive_int, default=10, help="fresh envs per node, final validation (10)"
    )
    tune.add_argument(
        "--startup-trials", type=non_negative_int, default=4, help="complete trials before pruning (4)"
    )
    tune.add_argument(
        "--prune-share",
        type=float,
        default=0.5,
        help="prune below this share of the best trial's mean over the same seeds, in (0, 1] (0.5)",
    )
    tune.add_argument("--out", default="tuning", help="tuning folder (default tuning)")
    tune.add_argument("--storage", help="Optuna storage URL (default sqlite:///OUT/STUDY/study.db)")
    tune.add_argument(
        "--into",
        help="hyperparameter file to merge the best settings into (default: OUT/tuned-HEAD-CREDIT.yml, "
        "OUT/tuned-local.yml for the local learners; a study with --los or --handover adds them to the name)",
    )
    tune.add_argument("--workers", type=positive_int, default=1, help="trials at once (processes, default 1)")
    tune.add_argument(
        "--backend", choices=("local", "ray"), default="local", help="local (Optuna) or ray (Tune + ASHA)"
    )
    tune.add_argument("--address", metavar="ADDR", help="--backend ray: the Ray cluster to join")
    tune.set_defaults(run=_cmd_tune)

    plot = commands.add_parser(
        "plot",
        help="plot a paper figure (or all) from stored results",
        formatter_class=formatter,
        description="Draw FIGURE from the results folder only (metrics.csv of the runs, the validation "
        "and system-model CSVs) and save it.\n\nfigures:\n"
        + "\n".join(f"  {n:<15} {paper}" for n, (paper, _) in FIGURE_INDEX.items())
        + "\n  all             every figure whose results exist",
    )
    plot.add_argument(
        "figure",
        choices=[*FIGURE_INDEX, "all"],
        metavar="FIGURE",
        help=f"one of: {_names([*FIGURE_INDEX, 'all'])}",
    )
    plot.add_argument("--results", default="results", help="results folder (default results)")
    plot.add_argument("--out", help="output file (one figure) or folder (default RESULTS/figures)")
    plot.add_argument(
        "--format", default="png", choices=("png", "pdf", "svg"), help="file format (default png)"
    )
    plot.add_argument("--dpi", type=positive_int, default=120, help="resolution (default 120)")
    plot.add_argument(
        "--threshold-mode",
        choices=THRESHOLD_MODES,
        help="which variant of the results (default: the experiment's own, relative for local_learners, "
        "absolute for the others)",
    )
    plot.set_defaults(run=_cmd_plot)

    for name, text, func in (
        ("evaluate", "validate a saved model (paper Sec. V.D): rate, CV, SD per node", _cmd_evaluate),
        ("render", "render one episode of a node's policy as a GIF", _cmd_render),
        (
            "decompose",
            "say whether a policy's flight or its RIS phases hold it back: validate it with each half "
            "swapped for aligned-hover's",
            _cmd_decompose,
        ),
    ):
        sub = commands.add_parser(
            name,
            help=text,
            formatter_class=formatter,
            description=text
            + ". MODEL is a model.zip or a run folder; the federation comes from the config.json beside it, "
            "else from --budget/--method/--n-hotspots/--env.",
        )
        sub.add_argument("model", metavar="MODEL", help="model .zip or run folder")
        sub.add_argument(
            "--method",
            choices=list(METHODS),
            default="fedpg-ap",
            help="without config.json: the model's method",
        )
        sub.add_argument(
            "--budget", choices=list(BUDGETS), default="paper", help="without config.json: its env settings"
        )
        sub.add_argument("--n-hotspots", type=positive_int, help="without config.json: N")
        sub.add_argument("--federation-seed", type=non_negative_int, default=0, help="without config.json")
        sub.add_argument(
            "--env",
            type=_env_pair,
            action="append",
            metavar="KEY=VALUE",
            help="without config.json: env setting",
        )
        sub.add_argument(
            "--seed", type=non_negative_int, default=0, help="seed of the environments (default 0)"
        )
        if name in ("evaluate", "decompose"):
            sub.add_argument(
                "--runs", type=at_least_two, default=100, help="fresh environments per node (paper: 100)"
            )
            if name == "evaluate":
                sub.add_argument(
                    "--references", action="store_true", help="also the reference policies (bounds)"
                )
            sub.add_argument("--json", help="also write the numbers to this JSON file")
        else:
            sub.add_argument("--gif", required=True, help="output GIF")
            sub.add_argument("--node", type=non_negative_int, default=0, help="node / hotspot (default 0)")
            sub.add_argument("--fps", type=float, default=4.0, help="frames per second (default 4)")
        sub.set_defaults(run=func)

    demo = commands.add_parser(
        "demo",
        help="train FedPG-AP briefly, validate it, write a figure, a GIF and a summary",
        description="The main job on its defaults: FedPG-AP on the default 5-hotspot federation for a short "
        "budget, validated beside the reference policies (sb3_fed.demo.run_demo).",
    )
    demo.add_argument("--out", default="out", help="output folder (default out)")
    demo.add_argument(
        "--traces", type=positive_int, default=4500, help="training budget in traces (default 4500)"
    )
    demo.add_argument("--seed", type=non_negative_int, default=0, help="seed (default 0)")
    demo.add_argument("--n-hotspots", type=positive_int, default=5, help="hotspots N (default 5)")
    demo.add_argument(
        "--eval-runs", type=positive_int, default=20, help="validation runs per node (default 20)"
    )
    demo.add_argument(
        "--net-arch",
        type=positive_int,
        nargs="+",
        metavar="UNITS",
        help="hidden layers (default 1024 512 256)",
    )
    demo.add_argument(
        "--env", type=_env_pair, action="append", metavar="KEY=VALUE", help="env setting, repeatable"
    )
    demo.add_argument("--save-model", action="store_true", help="also save the model")
    demo.add_argument("--quiet", action="store_true", help="print nothing")
    demo.set_defaults(run=_cmd_demo)
    return parser


#: commands that pick up where they stopped when run again
_RESUMABLE = ("train", "run", "tune")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sagin-fed``; returns the exit status.

    :param argv: the arguments (default ``sys.argv[1:]``)
    """
    os.environ.setdefault("MPLBACKEND", "Agg")
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)  # --help and usage errors exit here, before anything heavy loads
    # deferred so that --help does not load the results layer (importlib.metadata, numpy)
    from sb3_fed.experiments.results import ResultsMismatchError, RunFailedError

    prefix = f"{PROG} {args.command}: error:"
    try:
        return args.run(args)
    except KeyboardInterrupt:
        if args.command in _RESUMABLE:
            message = f"interrupted; rerun the same command to resume: {shlex.join([PROG, *argv])}"
        else:
            message = "interrupted"
        print(f"\n{PROG} {args.command}: {message}", file=sys.stderr)
        return 130
    except RunFailedError as error:
        print(f"{prefix} {error}", file=sys.stderr)
        return 1
    except (CliError, ResultsMismatchError, ValueError, FileNotFoundError, KeyError) as error:
        message = error.args[0] if isinstance(error, KeyError) and error.args else error
        print(f"{prefix} {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
