"""One function per paper figure, each reading only stored results and returning a matplotlib Figure.

Every number drawn comes from the results folder written by :mod:`sb3_fed.experiments.runner`
(``metrics.csv`` of the runs, the validation and system-model CSVs); nothing is a constant.
The same functions serve the CLI (``sagin-fed plot FIGURE --results DIR``) and the notebooks.

========================  ===========================================  ==============================
:data:`FIGURES` name      paper                                        function
========================  ===========================================  ==============================
``fig2-3``                Figs. 2-3 (system model)                     :func:`fig_system_model`
``fig5``                  Fig. 5: mean +- std of the total reward      :func:`fig_training_mean_std`
``fig6``, ``fig7``        Figs. 6, 7: reward and loss, median vs worst :func:`fig_median_worst`
``fig8``                  Fig. 8: early loss slope vs final loss std   :func:`fig_slope_std_scatter`
``table2``                Table II: threshold pairs, buffer areas      :func:`fig_threshold_table`
``fig9``, ``fig11``       Figs. 9, 11: as Fig. 5 for thresholds / e0   :func:`fig_training_mean_std`
``fig10``, ``fig12``      Figs. 10, 12: gradient distance              :func:`fig_grad_distance`
``fig13``                 Fig. 13: validation rate over time           :func:`fig_validation_rate`
``fig14``                 Fig. 14: CV vs SD                            :func:`fig_cv_sd`
``local_learners``        notebook 06: GPOMDP vs PPO vs A2C            :func:`fig_training_mean_std`
``byzantine_cartpole``    notebook 08 (FedPG-BR's Fig. 2): CartPole    :func:`fig_byzantine_cartpole`
``byzantine_sagin``       notebook 08: SAGIN, 1 of 5 faulty            :func:`fig_byzantine_sagin`
========================  ===========================================  ==============================

Conventions:

- Runs of one group sample different traces per epoch (B and M are random), so mean +- std
  over seeds is taken on a common grid of traces (200 points from the latest first epoch to
  the earliest last epoch), each run linearly interpolated (:func:`curve_mean_std`).
- Windows scale with the budget (stored in ``experiment.json``): "final" is the last
  ``final_traces`` (paper: 10,000 of 30,000), "early" the first ``early_traces`` (paper: 8,000).
- Median and worst run: ranked by final total reward (:func:`~sb3_fed.experiments.validation.median_and_worst`);
  the same two runs are drawn for every column (reward, loss, gradient distance).
"""

from __future__ import annotations

import inspect
import json
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from sagin_envs.files import atomic_path
from sb3_fed.experiments.grid import EXPERIMENTS, FIGURE_INDEX, buffer_area
from sb3_fed.experiments.results import RunData, experiment_dir, final_window_mean, load_manifest, load_runs
from sb3_fed.experiments.validation import median_and_worst, read_csv

#: points of the common traces grid of :func:`curve_mean_std`
GRID_POINTS = 200
_LABELS = {
    "total_reward": "total reward (sum over T of kbps)",
    "local_loss": "local loss (GPOMDP surrogate)",
    "master_loss": "master loss",
    "grad_distance_mean": "mean distance between local gradients",
}
_TRACES = "traces (local + master)"


def _figure(width: float = 7.0, height: float = 4.2) -> Figure:
    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


def _colors(n: int) -> list[Any]:
    cmap = colormaps["tab10"]
    return [cmap(i % 10) for i in range(n)]


def _valid(metrics: dict[str, np.ndarray], column: str) -> tuple[np.ndarray, np.ndarray]:
    if column not in metrics:
        raise KeyError(f"column {column!r} is not in metrics.csv; columns: {', '.join(metrics)}")
    traces, values = metrics["traces"], metrics[column]
    keep = np.isfinite(values)
    return traces[keep], values[keep]


def curve_mean_std(
    runs: Sequence[RunData], column: str, n_points: int = GRID_POINTS
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and std over runs of ``column`` on a common grid of traces.

    :param runs: the runs of one group (>= 1)
    :param column: a ``metrics.csv`` column
    :param n_points: grid points, from the latest first epoch to the earliest last epoch
    :return: (traces grid, mean, std) with std the population std (ddof = 0) over runs
    """
    curves = [_valid(run.metrics, column) for run in runs]
    curves = [(x, y) for x, y in curves if x.size]
    if not curves:
        raise ValueError(f"no finite values of {column!r} in the runs")
    low = max(x[0] for x, _ in curves)
    high = min(x[-1] for x, _ in curves)
    grid = np.linspace(low, high, n_points) if high > low else np.array([low])
    values = np.stack([np.interp(grid, x, y) for x, y in curves])
    return grid, values.mean(axis=0), values.std(axis=0)


def early_slope(metrics: dict[str, np.ndarray], column: str, early_traces: int) -> float:
    """Slope of a least-squares line of ``column`` over the early window, per 1,000 traces (Fig. 8).

    Uses the epochs with traces <= ``early_traces`` (at least the first two epochs).

    :param metrics: one run's columns
    :param column: e.g. ``"local_loss"``
    :param early_traces: the window (paper: 8,000)
    """
    traces, values = _valid(metrics, column)
    keep = traces <= early_traces
    if keep.sum() < 2:
        keep = np.arange(traces.size) < 2
    if keep.sum() < 2:
        return float("nan")
    return float(np.polyfit(traces[keep] / 1e3, values[keep], deg=1)[0])


def final_std(metrics: dict[str, np.ndarray], column: str, final_traces: int) -> float:
    """Std of ``column`` over the epochs of the final window (Fig. 8, the insets of Figs. 5, 9, 11 per run).

    :param metrics: one run's columns
    :param column: e.g. ``"local_loss"``
    :param final_traces: the window (paper: the last 10,000 traces)
    """
    traces, values = _valid(metrics, column)
    if traces.size == 0:
        return float("nan")
    return float(values[traces >= traces[-1] - final_traces].std())


def _groups(
    results: Any, experiment: str, threshold_mode: str | None
) -> tuple[dict[str, Any], list[tuple[dict, list[RunData]]]]:
    manifest = load_manifest(results, experiment, threshold_mode)
    by_group = load_runs(results, experiment, threshold_mode)
    groups = [(g, by_group.get(g["group"], [])) for g in manifest["groups"]]
    if not any(runs for _, runs in groups):
        raise FileNotFoundError(
            f"no finished runs of {experiment!r} in {experiment_dir(results, experiment, threshold_mode)}; "
            f"run `sagin-fed run {experiment} --out {results}` first"
        )
    return manifest, groups


def _title(manifest: dict[str, Any], what: str, figure: str | None) -> str:
    mode = ", relative thresholds" if manifest.get("threshold_mode") == "relative" else ""
    where = f"{figure}: " if figure else ""
    return f"{where}{what}\n{manifest['experiment']}, budget {manifest['budget']}{mode}"


#: the inset's boxes in axes coordinates, in order of preference: lower right, upper right
INSET_BOXES = ((0.58, 0.1, 0.38, 0.32), (0.58, 0.58, 0.38, 0.32))
# the third place for the inset, on the left under the legend (its top follows the legend)
_LEFT_INSET = (0.08, 0.3, 0.36)  # left, width, height


def _free_corner(
    ax: Any, curves: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]], legend: Any = None
) -> tuple[float, ...]:
    """The inset's box: of the lower-right and upper-right boxes of :data:`INSET_BOXES` and,
    given the ``legend``, a box on the left under it, the one that hides the fewest points of the
    mean +- std bands (the first on a tie), so the inset does not cover the curves' late stage.

    :param ax: the axes, with their final limits
    :param curves: ``(grid, mean, std)`` per band
    :param legend: the axes' legend (upper left), drawn already; None: right-hand boxes only
    """
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    boxes = list(INSET_BOXES)
    if legend is not None:
        renderer = ax.figure.canvas.get_renderer()
        legend_bottom = ax.transAxes.inverted().transform(legend.get_window_extent(renderer))[0, 1]
        left, width, height = _LEFT_INSET
        top = legend_bottom - 0.09  # room for the inset's title
        if top - height >= INSET_BOXES[0][1]:
            boxes.append((left, top - height, width, height))

    def hidden(box: tuple[float, ...]) -> int:
        left, bottom, width, height = box
        count = 0
        for grid, mean, std in curves:
            u = (grid - x0) / (x1 - x0)
            inside_x = (u >= left) & (u <= left + width)
            for y in (mean - std, mean, mean + std):
                v = (y - y0) / (y1 - y0)
                count += int(np.sum(inside_x & (v >= bottom) & (v <= bottom + height)))
        return count

    return min(boxes, key=hidden)


def fig_training_mean_std(
    results: str | os.PathLike,
    experiment: str = "training_comparison",
    column: str = "total_reward",
    threshold_mode: str | None = None,
    figure: str | None = None,
) -> Figure:
    """Mean +- std over seeds of ``column`` vs traces, one band per group, with an inset of the std
    over the final window (Figs. 5, 9, 11).

    :param results: the results folder
    :param experiment: ``training_comparison`` (Fig. 5), ``thresholds`` (Fig. 9),
        ``initial_partition`` (Fig. 11) or ``local_learners``
    :param column: a ``metrics.csv`` column
    :param threshold_mode: which variant of the experiment (None: the experiment's own)
    :param figure: the paper figure's name for the title (e.g. ``"Fig. 5"``)
    """
    manifest, groups = _groups(results, experiment, threshold_mode)
    fig = _figure()
    ax = fig.add_subplot()
    curves = []
    for color, (group, runs) in zip(_colors(len(groups)), groups):
        if not runs:
            continue
        grid, mean, std = curve_mean_std(runs, column)
        ax.plot(
            grid,
            mean,
            color=color,
            label=f"{group['label']} ({len(runs)} runs)",
            gid=f"mean:{group['group']}",
        )
        ax.fill_between(grid, mean - std, mean + std, color=color, alpha=0.2, linewidth=0)
        curves.append((group, color, grid, mean, std))
    legend = ax.legend(fontsize=7, loc="upper left")
    inset = ax.inset_axes(_free_corner(ax, [(g, m, s) for _, _, g, m, s in curves], legend))
    for group, color, grid, _, std in curves:
        late = grid >= grid[-1] - manifest["final_traces"]
        inset.plot(grid[late], std[late], color=color, gid=f"std:{group['group']}")
    inset.set_title(f"std, final {manifest['final_traces']:,} traces", fontsize=7)
    inset.tick_params(labelsize=6)
    ax.set_xlabel(_TRACES)
    ax.set_ylabel(_LABELS.get(column, column))
    ax.set_title(_title(manifest, "mean +- std over runs", figure), fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


# --- Byzantine nodes (experiment ``byzantine``) -------------------------------------------------

#: FedPG-BR's success level on CartPole (episodes end at 500 steps)
CARTPOLE_SOLVED = 450.0


def _byzantine_groups(
    results: Any, env: str, threshold_mode: str | None = None
) -> tuple[dict[str, Any], dict[str, dict[str, tuple[dict, list[RunData]]]]]:
    """The ``byzantine`` groups of ``env`` (``"cartpole"`` / ``"sagin"``) as attack -> rule -> (group, runs)."""
    manifest, groups = _groups(results, "byzantine", threshold_mode)
    table: dict[str, dict[str, tuple[dict, list[RunData]]]] = {}
    for group, runs in groups:
        prefix, attack, rule = group["group"].split("-", 2)
        if prefix == env and runs:  # groups not run (yet) get no curve, attacks without runs no panel
            table.setdefault(attack, {})[rule] = (group, runs)
    if not table:
        raise FileNotFoundError(
            f"no finished {env} runs of 'byzantine' in {experiment_dir(results, 'byzantine', threshold_mode)}; "
            f"run `sagin-fed run byzantine --out {results}` first"
        )
    return manifest, table


def per_node_traces(run: RunData) -> RunData:
    """``run`` with its x axis in traces per node as FedPG-BR counts them, all traces / (N + 1).

    Its ``traces`` column holds every trace sampled (the N nodes' and the master's); FedPG-BR's
    x axis spreads them over the N agents and the server.
    """
    metrics = dict(run.metrics)
    metrics["traces"] = run.metrics["traces"] / (run.spec.n_hotspots + 1)
    return RunData(run.run_id, run.spec, metrics, run.done, run.run_dir)


def honest_reward(run: RunData, faulty: Iterable[int] | None = None) -> RunData:
    """``run`` with a column ``honest_reward``: the mean total reward over its nodes without a fault.

    A random-action node's own low reward and a crashed node's missing one are not the rule's doing,
    so the SAGIN part of ``byzantine`` compares rules on the honest nodes.

    :param run: a run of ``byzantine``
    :param faulty: the nodes to leave out (None: the run's own faulty nodes); an attack-free run
        scored on an attacked run's honest nodes is the like-for-like reference
    """
    faulty = set(run.spec.faulty_nodes if faulty is None else faulty)
    columns = [f"total_reward_node_{n}" for n in range(run.spec.n_hotspots) if n not in faulty]
    metrics = dict(run.metrics)
    metrics["honest_reward"] = np.nanmean(np.stack([run.metrics[c] for c in columns]), axis=0)
    return RunData(run.run_id, run.spec, metrics, run.done, run.run_dir)


def first_reaching(run: RunData, level: float = CARTPOLE_SOLVED) -> float:
    """Traces per node (all traces / (N + 1)) at the first greedy evaluation >= ``level``; NaN if none.

    :param run: a CartPole run of ``byzantine``
    :param level: the greedy return to reach (FedPG-BR: 450 of CartPole's 500)
    """
    traces, values = _valid(per_node_traces(run).metrics, "greedy_return")
    reached = np.flatnonzero(values >= level)
    return float(traces[reached[0]]) if reached.size else float("nan")


def byzantine_cartpole_summary(results: str | os.PathLike, last: int = 3) -> list[dict[str, Any]]:
    """The CartPole part of ``byzantine``, one row per (attack, rule).

    Columns: ``attack``, ``rule``, ``runs``, ``traces_per_node`` (at the end), ``final_greedy``
    (mean over seeds of each run's mean over its ``last`` greedy evaluations) and
    ``final_greedy_std`` (over seeds), ``reached_450`` (seeds whose greedy return reached 450) and
    ``first_450`` (mean traces per node at the first such evaluation, over the seeds that reached it).

    :param results: the results folder
    :param last: greedy evaluations at the end of each run to average over
    """
    _, table = _byzantine_groups(results, "cartpole")
    rows = []
    for attack, rules in table.items():
        for rule, (_, runs) in rules.items():
            if not runs:
                continue
            finals = np.array([_valid(r.metrics, "greedy_return")[1][-last:].mean() for r in runs])
            firsts = np.array([first_reaching(r) for r in runs])
            rows.append(
                {
                    "attack": attack,
                    "rule": rule,
                    "runs": len(runs),
                    "traces_per_node": float(
                        np.mean([per_node_traces(r).metrics["traces"][-1] for r in runs])
                    ),
                    "final_greedy": float(finals.mean()),
                    "final_greedy_std": float(finals.std()),
                    "reached_450": int(np.isfinite(firsts).sum()),
                    "first_450": float(np.nanmean(firsts)) if np.isfinite(firsts).any() else float("nan"),
                }
            )
    return rows


def byzantine_sagin_summary(results: str | os.PathLike) -> list[dict[str, Any]]:
    """The SAGIN part of ``byzantine``, one row per (attack, rule).

    Columns: ``attack``, ``rule``, ``runs``, ``final_reward`` (mean over seeds of the honest nodes'
    total reward over the final window, the experiments' "final total reward"), ``final_reward_std``
    and ``share_of_attack_free``: ``final_reward`` / the attack-free mean rule's (plain FedPG-AP)
    on the same honest nodes, since the hotspots differ in what they can reach.

    :param results: the results folder
    """
    manifest, table = _byzantine_groups(results, "sagin")
    window = manifest["final_traces"]

    def final(runs: list[RunData], faulty: set[int] | None = None) -> np.ndarray:
        return np.array(
            [final_window_mean(honest_reward(r, faulty).metrics, "honest_reward", window) for r in runs]
        )

    reference = table.get("none", {}).get("mean", (None, []))[1]
    rows = []
    for attack, rules in table.items():
        for rule, (_, runs) in rules.items():
            if runs:
                values = final(runs)
                faulty = set(runs[0].spec.faulty_nodes)
                base = float(final(reference, faulty).mean()) if reference else float("nan")
                rows.append(
                    {
                        "attack": attack,
                        "rule": rule,
                        "runs": len(runs),
                        "final_reward": float(values.mean()),
                        "final_reward_std": float(values.std()),
                        "share_of_attack_free": float(values.mean() / base),
                    }
                )
    return rows


def _panels(n: int, width: float = 3.6, height: float = 3.0) -> tuple[Figure, list[Any]]:
    fig = _figure(width * n, height + 0.6)
    axes = [fig.add_subplot(1, n, i + 1) for i in range(n)]
    return fig, axes


def fig_byzantine_cartpole(results: str | os.PathLike, threshold_mode: str | None = None) -> Figure:
    """CartPole in FedPG-BR's setting (its Fig. 2): greedy return of the global policy vs traces per
    node, mean +- std over seeds, one panel per attack (the first without), one curve per rule.

    :param results: the results folder
    :param threshold_mode: which variant of the experiment (None: its own)
    """
    manifest, table = _byzantine_groups(results, "cartpole", threshold_mode)
    attacks = list(table)
    rules = list(dict.fromkeys(rule for rules in table.values() for rule in rules))
    colors = dict(zip(rules, _colors(len(rules))))
    fig, axes = _panels(len(attacks))
    for ax, attack in zip(axes, attacks):
        for rule, (group, runs) in table[attack].items():
            if not runs:
                continue
            grid, mean, std = curve_mean_std([per_node_traces(r) for r in runs], "greedy_return")
            color = colors[rule]
            ax.plot(grid, mean, color=color, label=f"{rule} ({len(runs)})", gid=f"mean:{group['group']}")
            ax.fill_between(grid, mean - std, mean + std, color=color, alpha=0.15, linewidth=0)
        ax.axhline(CARTPOLE_SOLVED, color="gray", linestyle=":", linewidth=1)
        n_faulty = len(next(iter(table[attack].values()))[0].get("faults", []))
        ax.set_title("no attack" if attack == "none" else f"{attack}, {n_faulty} of 10", fontsize=9)
        ax.set_xlabel("traces per node")
        ax.set_ylim(0, 520)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("greedy return")
    axes[0].legend(fontsize=7, loc="upper left")
    fig.suptitle(
        f"CartPole-v1, 10 nodes (FedPG-BR's setting): mean +- std over seeds; budget {manifest['budget']}",
        fontsize=10,
    )
    fig.tight_layout()
    return fig


def fig_byzantine_sagin(results: str | os.PathLike, threshold_mode: str | None = None) -> Figure:
    """The SAGIN federation with 1 of 5 nodes faulty: the honest nodes' total reward vs traces,
    mean +- std over seeds, one panel per attack, one curve per rule, the attack-free mean rule
    on the same honest nodes dashed in every panel and, where run, the mean with node 0 silent
    (``sagin-crash-mean``, a perfect filter's reference) dotted.

    :param results: the results folder
    :param threshold_mode: which variant of the experiment (None: its own)
    """
    manifest, table = _byzantine_groups(results, "sagin", threshold_mode)
    silent = table.get("crash", {}).get("mean", (None, []))[1]
    attacks = [a for a in table if a not in ("none", "crash")]
    rules = list(dict.fromkeys(rule for rules in table.values() for rule in rules))
    colors = dict(zip(rules, _colors(len(rules))))
    reference = table.get("none", {}).get("mean", (None, []))[1]
    fig, axes = _panels(len(attacks))
    for ax, attack in zip(axes, attacks):
        if reference:
            first = next((runs[0] for _, runs in table[attack].values() if runs), None)
            faulty = set(first.spec.faulty_nodes) if first is not None else None
            free = [honest_reward(r, faulty) for r in reference]
            grid, mean, _ = curve_mean_std(free, "honest_reward")
            ax.plot(grid, mean, color="black", linestyle="--", linewidth=1, label="mean, no attack")
        if silent:
            grid, mean, _ = curve_mean_std([honest_reward(r) for r in silent], "honest_reward")
            ax.plot(grid, mean, color="gray", linestyle=":", linewidth=1.2, label="mean, node 0 silent")
        for rule, (group, runs) in table[attack].items():
            if not runs:
                continue
            grid, mean, std = curve_mean_std([honest_reward(r) for r in runs], "honest_reward")
            color = colors[rule]
            ax.plot(grid, mean, color=color, label=f"{rule} ({len(runs)})", gid=f"mean:{group['group']}")
            ax.fill_between(grid, mean - std, mean + std, color=color, alpha=0.15, linewidth=0)
        ax.set_title(f"{attack}, 1 of 5", fontsize=9)
        ax.set_xlabel(_TRACES)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("honest nodes' total reward")
    # one legend beside the last panel, over every panel's curves (not every rule ran under every
    # attack): with a dozen rules a legend inside a panel hides its curves
    labelled = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            labelled.setdefault(label, handle)
    axes[-1].legend(
        list(labelled.values()),
        list(labelled),
        fontsize=7,
        loc="upper left",
        bbox_to_anchor=(1.02, 1.0),
        borderaxespad=0.0,
    )
    fig.suptitle(
        f"SAGIN federation, FedPG-AP, 1 faulty node: mean +- std over seeds; budget {manifest['budget']}",
        fontsize=10,
    )
    fig.tight_layout()
    return fig


def fig_median_worst(
    results: str | os.PathLike,
    experiment: str = "training_comparison",
    column: str = "total_reward",
    threshold_mode: str | None = None,
    figure: str | None = None,
) -> Figure:
    """``column`` per epoch of each group's median run (solid) and worst run (dashed) (Figs. 6, 7).

    :param results: the results folder
    :param experiment: a training experiment
    :param column: ``total_reward`` (Fig. 6), ``local_loss`` (Fig. 7), ``grad_distance_mean`` (Figs. 10, 12)
    :param threshold_mode: which variant of the experiment (None: the experiment's own)
    :param figure: the paper figure's name for the title
    """
    manifest, groups = _groups(results, experiment, threshold_mode)
    fig = _figure()
    ax = fig.add_subplot()
    for color, (group, runs) in zip(_colors(len(groups)), groups):
        if not runs:
            continue
        median, worst = median_and_worst(runs, manifest["final_traces"])
        for run, style, name in ((median, "-", "median"), (worst, "--", "worst")):
            if name == "worst" and run is median:
                continue
            traces, values = _valid(run.metrics, column)
            ax.plot(
                traces,
                values,
                style,
                color=color,
                label=f"{group['label']} {name} ({run.run_id})",
                gid=f"{name}:{group['group']}:{run.run_id}",
            )
    ax.set_xlabel(_TRACES)
    ax.set_ylabel(_LABELS.get(column, column))
    ax.set_title(_title(manifest, "median (solid) vs worst (dashed) run", figure), fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    return fig


def fig_grad_distance(
    results: str | os.PathLike,
    experiment: str = "thresholds",
    threshold_mode: str | None = None,
    figure: str | None = None,
) -> Figure:
    """Mean distance between local gradients, median vs worst run (Figs. 10, 12).

    :param results: the results folder
    :param experiment: ``thresholds`` (Fig. 10) or ``initial_partition`` (Fig. 12)
    :param threshold_mode: which variant of the experiment (None: the experiment's own)
    :param figure: the paper figure's name for the title
    """
    return fig_median_worst(results, experiment, "grad_distance_mean", threshold_mode, figure)


def slope_std_points(
    results: str | os.PathLike,
    experiment: str = "training_comparison",
    column: str = "local_loss",
    threshold_mode: str | None = None,
) -> list[dict[str, Any]]:
    """Fig. 8's points: early slope and final std of ``column`` for each group's median and worst run.

    :return: rows with group, label, which (``median`` / ``worst``), run_id, early_slope, final_std
    """
    manifest, groups = _groups(results, experiment, threshold_mode)
    points = []
    for group, runs in groups:
        if not runs:
            continue
        median, worst = median_and_worst(runs, manifest["final_traces"])
        for which, run in (("median", median), ("worst", worst)):
            points.append(
                {
                    "group": group["group"],
                    "label": group["label"],
                    "which": which,
                    "run_id": run.run_id,
                    "early_slope": early_slope(run.metrics, column, manifest["early_traces"]),
                    "final_std": final_std(run.metrics, column, manifest["final_traces"]),
                }
            )
    return points


def fig_slope_std_scatter(
    results: str | os.PathLike,
    experiment: str = "training_comparison",
    column: str = "local_loss",
    threshold_mode: str | None = None,
    figure: str | None = None,
) -> Figure:
    """Early slope of the loss (first 8,000 traces, scaled) vs its std over the final 10,000
    (scaled), median (o) and worst (x) run of each group (Fig. 8).

    :param results: the results folder
    :param experiment: a training experiment
    :param column: the loss column
    :param threshold_mode: which variant of the experiment (None: the experiment's own)
    :param figure: the paper figure's name for the title
    """
    manifest = load_manifest(results, experiment, threshold_mode)
    points = slope_std_points(results, experiment, column, threshold_mode)
    names = [g["group"] for g in manifest["groups"]]
    colors = dict(zip(names, _colors(len(names))))
    fig = _figure(6.0, 4.4)
    ax = fig.add_subplot()
    for point in points:
        marker = "o" if point["which"] == "median" else "x"
        ax.scatter(
            [point["early_slope"]],
            [point["final_std"]],
            marker=marker,
            color=colors[point["group"]],
            s=50,
            label=f"{point['label']} {point['which']}",
            gid=f"{point['which']}:{point['group']}:{point['run_id']}",
        )
    ax.set_xlabel(f"slope of {column} over the first {manifest['early_traces']:,} traces (per 1,000 traces)")
    ax.set_ylabel(f"std of {column}, final {manifest['final_traces']:,} traces")
    ax.set_title(_title(manifest, "learning speed vs convergence (o median, x worst)", figure), fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    return fig


def threshold_table(results: str | os.PathLike, threshold_mode: str | None = None) -> list[dict[str, Any]]:
    """Table II with the stored outcome: per threshold pair the buffer area A = pi (far^2 - close^2)
    and the final total reward (mean and std over seeds), with the mean partition e_n over nodes,
    epochs and seeds (how much the pair personalised).

    :param results: the results folder (``thresholds`` experiment)
    :param threshold_mode: which variant (None: the experiment's own, absolute)
    """
    manifest, groups = _groups(results, "thresholds", threshold_mode)
    rows = []
    for group, runs in groups:
        finals = np.array(
            [final_window_mean(r.metrics, "total_reward", manifest["final_traces"]) for r in runs]
        )
        partitions = [
            np.nanmean([r.metrics[c] for c in r.metrics if c.startswith("partition_node_")]) for r in runs
        ]
        thresholds = tuple(group["thresholds"])
        rows.append(
            {
                "group": group["group"],
                "thresholds": thresholds,
                "paper_thresholds": tuple(group["paper_thresholds"]),
                "buffer_area": buffer_area(thresholds),
                "buffer_area_over_pi": buffer_area(thresholds) / np.pi,
                "runs": len(runs),
                "final_reward_mean": float(finals.mean()) if finals.size else float("nan"),
                "final_reward_std": float(finals.std()) if finals.size else float("nan"),
                "mean_partition": float(np.mean(partitions)) if partitions else float("nan"),
            }
        )
    return rows


def fig_threshold_table(results: str | os.PathLike, threshold_mode: str | None = None) -> Figure:
    """Table II: threshold pairs, buffer areas and the stored final reward of each pair.

    :param results: the results folder
    :param threshold_mode: which variant (None: the experiment's own, absolute)
    """
    manifest = load_manifest(results, "thresholds", threshold_mode)
    rows = threshold_table(results, threshold_mode)
    fig = _figure(8.0, 2.8)
    ax = fig.add_subplot()
    ax.axis("off")
    header = ["[close, far]", "buffer area A", "final reward (mean +- std)", "mean e_n", "runs"]
    cells = [
        [
            f"({r['thresholds'][0]:g}, {r['thresholds'][1]:g})",
            f"{r['buffer_area_over_pi']:.2f} pi",
            f"{r['final_reward_mean']:.4g} +- {r['final_reward_std']:.2g}",
            f"{r['mean_partition']:.2f}",
            str(r["runs"]),
        ]
        for r in rows
    ]
    table = ax.table(cellText=cells, colLabels=header, loc="center", cellLoc="center")
    table.auto_set_font_size(False)
    table.set_fontsize(8)
    ax.set_title(_title(manifest, "threshold pairs and buffer areas", "Table II"), fontsize=9)
    fig.tight_layout()
    return fig


def _validation_dir(results: str | os.PathLike, threshold_mode: str | None) -> Any:
    path = experiment_dir(results, "validation", threshold_mode)
    if not (path / "DONE").exists():
        mode = " --threshold-mode relative" if threshold_mode == "relative" else ""
        raise FileNotFoundError(
            f"no validation results in {path}; run `sagin-fed run validation --out {results}{mode}` first"
        )
    return path


def fig_validation_rate(
    results: str | os.PathLike, threshold_mode: str | None = None, node: str = "all"
) -> Figure:
    """Mean downlink rate over the period T of each method's median run and of the reference
    policies, mean over the validation runs (Fig. 13).

    :param results: the results folder
    :param threshold_mode: which variant (None: the experiment's own, absolute)
    :param node: ``"all"`` (every node's runs) or ``"node_n"``
    """
    rows = [
        r
        for r in read_csv(_validation_dir(results, threshold_mode) / "rate_over_time.csv")
        if r["node"] == node
    ]
    if not rows:
        raise ValueError(f"no validation rows for node {node!r}")
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    fig = _figure()
    ax = fig.add_subplot()
    methods = [p for p in policies if next(r for r in rows if r["policy"] == p)["kind"] == "method"]
    colors = dict(zip(methods, _colors(len(methods))))
    for policy in policies:
        mine = [r for r in rows if r["policy"] == policy]
        slots = np.array([int(r["slot"]) for r in mine])
        rate = np.array([float(r["mean_rate_kbps"]) for r in mine])
        if mine[0]["kind"] == "method":
            ax.plot(
                slots, rate, marker=".", color=colors[policy], label=mine[0]["label"], gid=f"rate:{policy}"
            )
        else:
            ax.plot(
                slots,
                rate,
                "--",
                color="0.5",
                linewidth=1,
                label=f"{mine[0]['label']} (reference)",
                gid=f"rate:{policy}",
            )
            ax.annotate(
                mine[0]["label"],
                (slots[-1], rate[-1]),
                xytext=(3, 0),
                textcoords="offset points",
                fontsize=6,
                color="0.4",
            )
    ax.set_yscale("log")
    ax.set_xlabel("slot t")
    ax.set_ylabel("mean downlink rate of active users (kbps)")
    ax.set_title(f"validation: median runs, {node} (Fig. 13)", fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def validation_summary(results: str | os.PathLike, threshold_mode: str | None = None) -> list[dict[str, Any]]:
    """The stored ``summary.csv`` of the validation, numbers as floats.

    :param results: the results folder
    :param threshold_mode: which variant (None: the experiment's own, absolute)
    """
    rows = read_csv(_validation_dir(results, threshold_mode) / "summary.csv")
    for row in rows:
        for key in ("mean_rate_kbps", "cv", "sd"):
            row[key] = float(row[key])
        row["n_runs"] = int(row["n_runs"])
    return rows


def fig_cv_sd(results: str | os.PathLike, threshold_mode: str | None = None, node: str = "all") -> Figure:
    """Coefficient of variation (std / mean over runs) vs slope deviation (|slope| of the mean
    rate over time) of every validated policy (Fig. 14).

    :param results: the results folder
    :param threshold_mode: which variant (None: the experiment's own, absolute)
    :param node: ``"all"`` or ``"node_n"``
    """
    rows = [r for r in validation_summary(results, threshold_mode) if r["node"] == node]
    methods = [r for r in rows if r["kind"] == "method"]
    colors = _colors(len(methods))
    fig = _figure(6.0, 4.4)
    ax = fig.add_subplot()
    for color, row in zip(colors, methods):
        ax.scatter(
            [row["cv"]], [row["sd"]], color=color, s=60, label=row["label"], gid=f"cvsd:{row['policy']}"
        )
    for row in (r for r in rows if r["kind"] == "reference"):
        ax.scatter([row["cv"]], [row["sd"]], color="0.5", marker="s", s=30, gid=f"cvsd:{row['policy']}")
        ax.annotate(
            f"{row['label']} (ref.)",
            (row["cv"], row["sd"]),
            xytext=(5, 3),
            textcoords="offset points",
            fontsize=6,
            color="0.4",
        )
    ax.set_xlabel("CV of the mean rate over runs")
    ax.set_ylabel("SD: |slope| of the mean rate over time (kbps per slot)")
    ax.set_title(f"stability of the downlink rate, {node} (Fig. 14)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def fig_system_model(results: str | os.PathLike) -> Figure:
    """The system model (Figs. 2-3): hotspot geometry, orbit and handover of both rules, the FAS
    port correlation, and FAS vs single-antenna users' rate CDFs at both link budgets.

    :param results: the results folder (``system_model`` experiment)
    """
    path = experiment_dir(results, "system_model")
    if not (path / "DONE").exists():
        raise FileNotFoundError(
            f"no system-model results in {path}; run `sagin-fed run system_model --out {results}` first"
        )
    system = json.loads((path / "system.json").read_text())
    fig = _figure(13.0, 7.6)
    axes = fig.subplots(2, 3)
    # (a) geometry: every hotspot's users, the UAV's take-off point
    ax = axes[0, 0]
    users = read_csv(path / "users.csv")
    nodes = sorted({int(r["node"]) for r in users})
    for color, node in zip(_colors(len(nodes)), nodes):
        for fas, marker in ((1, "D"), (0, "o")):
            mine = [r for r in users if int(r["node"]) == node and int(r["fas"]) == fas]
            ax.scatter(
                [float(r["x_m"]) for r in mine],
                [float(r["y_m"]) for r in mine],
                color=color,
                marker=marker,
                s=18,
                label=f"hotspot {node}" if fas == 1 else None,
            )
    half_x, half_y = system["area_m"]
    ax.plot(
        [-half_x, half_x, half_x, -half_x, -half_x], [-half_y, -half_y, half_y, half_y, -half_y], "k-", lw=0.8
    )
    ax.scatter(
        [system["uav_start_m"][0]],
        [system["uav_start_m"][1]],
        marker="^",
        color="k",
        s=60,
        label="UAV take-off",
    )
    ax.set_aspect("equal")
    ax.set_title("users of each hotspot (diamond: FAS)", fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=5, loc="lower right", ncol=2, framealpha=0.6)
    # (b) orbit and handover: elevation of the serving satellite over three passes of each rule,
    # time in units of the rule's pass duration Delta t; (c) what an episode's slots sample
    orbit = read_csv(path / "orbit.csv")
    for rule, color in (("paper", "tab:blue"), ("elevation", "tab:orange")):
        fine = [r for r in orbit if r["handover"] == rule and r["kind"] == "continuous"]
        times = np.array([float(r["time_s"]) for r in fine])
        duration = times[-1] / 3.0
        axes[0, 1].plot(
            times / duration,
            [float(r["elevation_deg"]) for r in fine],
            color=color,
            label=f"handover={rule!r}, pass {duration:.3g} s",
            gid=f"orbit:{rule}:continuous",
        )
        slots = [r for r in orbit if r["handover"] == rule and r["kind"] == "slot"]
        axes[0, 2].plot(
            [float(r["time_s"]) / system["slot_duration_s"] for r in slots],
            [float(r["elevation_deg"]) for r in slots],
            "o-",
            ms=3,
            color=color,
            label=f"handover={rule!r}",
            gid=f"orbit:{rule}:slot",
        )
    axes[0, 1].set_title("serving satellite over 3 passes (LEO orbit, handover)", fontsize=9)
    axes[0, 1].set_xlabel("time / pass duration")
    axes[0, 2].set_title(f"elevation at the {system['horizon']} slots of an episode", fontsize=9)
    axes[0, 2].set_xlabel("slot t")
    for ax in axes[0, 1:]:
        ax.set_ylabel("elevation seen from the UAV (deg)")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    # (d) FAS port correlation
    ax = axes[1, 0]
    correlation = np.array(
        [[float(v) for v in row.values()] for row in read_csv(path / "fas_correlation.csv")]
    )
    image = ax.imshow(correlation, cmap="RdBu_r", vmin=-1, vmax=1)
    fig.colorbar(image, ax=ax, fraction=0.046)
    ax.set_title(f"FAS port correlation, {system['ports'][0]} x {system['ports'][1]} ports", fontsize=9)
    ax.set_xlabel("port h'")
    ax.set_ylabel("port h")
    # (e, f) rate CDFs, FAS vs single antenna, both link budgets
    cdf = read_csv(path / "rate_cdf.csv")
    for ax, budget in ((axes[1, 1], "paper"), (axes[1, 2], "physical")):
        for user, color in (("fas", "tab:purple"), ("single_antenna", "tab:gray")):
            mine = [r for r in cdf if r["link_budget"] == budget and r["user"] == user]
            if mine:
                ax.plot(
                    [float(r["rate_kbps"]) for r in mine],
                    [float(r["quantile"]) for r in mine],
                    color=color,
                    label=user.replace("_", " "),
                    gid=f"cdf:{budget}:{user}",
                )
        ax.set_xscale("log")
        ax.set_title(f"rate CDF, link_budget={budget!r} (aligned hover)", fontsize=9)
        ax.set_xlabel("user rate (kbps)")
        ax.set_ylabel("CDF")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.suptitle("system model (Figs. 2-3)", fontsize=10)
    fig.tight_layout()
    return fig


@dataclass(frozen=True)
class FigureEntry:
    """
    One entry of :data:`FIGURES`.

    :param function: the figure function
    :param paper: what it shows of the paper
    :param experiment: the experiment it reads
    :param kwargs: fixed arguments of the function
    """

    function: Callable[..., Figure]
    paper: str
    experiment: str
    kwargs: dict[str, Any] = field(default_factory=dict)


_FUNCTIONS: dict[str, tuple[Callable[..., Figure], dict[str, Any]]] = {
    "fig2-3": (fig_system_model, {}),
    "fig5": (fig_training_mean_std, {}),
    "fig6": (fig_median_worst, {"column": "total_reward"}),
    "fig7": (fig_median_worst, {"column": "local_loss"}),
    "fig8": (fig_slope_std_scatter, {}),
    "table2": (fig_threshold_table, {}),
    "fig9": (fig_training_mean_std, {"experiment": "thresholds"}),
    "fig10": (fig_grad_distance, {"experiment": "thresholds"}),
    "fig11": (fig_training_mean_std, {"experiment": "initial_partition"}),
    "fig12": (fig_grad_distance, {"experiment": "initial_partition"}),
    "fig13": (fig_validation_rate, {}),
    "fig14": (fig_cv_sd, {}),
    "local_learners": (fig_training_mean_std, {"experiment": "local_learners"}),
    "byzantine_cartpole": (fig_byzantine_cartpole, {}),
    "byzantine_sagin": (fig_byzantine_sagin, {}),
}
#: figure name -> its function, the paper's figure and the experiment it reads
#: (names and titles: :data:`~sb3_fed.experiments.grid.FIGURE_INDEX`)
FIGURES: dict[str, FigureEntry] = {
    name: FigureEntry(_FUNCTIONS[name][0], paper, experiment, _FUNCTIONS[name][1])
    for name, (paper, experiment) in FIGURE_INDEX.items()
}
assert set(_FUNCTIONS) == set(FIGURE_INDEX) and all(e.experiment in EXPERIMENTS for e in FIGURES.values())


def plot_figure(
    name: str, results: str | os.PathLike, threshold_mode: str | None = None, **kwargs: Any
) -> Figure:
    """The figure called ``name`` (a key of :data:`FIGURES`) from the stored results.

    :param name: e.g. ``"fig5"``; an unknown name lists the valid ones
    :param results: the results folder
    :param threshold_mode: which variant of the experiments (not used by ``fig2-3``); None: each
        experiment's own (relative for ``local_learners``, absolute for the others)
    :param kwargs: more arguments of the figure function
    """
    if name not in FIGURES:
        raise ValueError(f"unknown figure {name!r}; valid figures: {', '.join(FIGURES)}")
    entry = FIGURES[name]
    arguments = {**entry.kwargs, **kwargs}
    parameters = inspect.signature(entry.function).parameters
    if "threshold_mode" in parameters:
        arguments["threshold_mode"] = threshold_mode
    if "figure" in parameters and "figure" not in arguments:
        arguments["figure"] = entry.paper.split(":")[0]
    return entry.function(results, **arguments)


def save_figure(fig: Figure, path: str | os.PathLike, dpi: int = 120) -> None:
    """Save ``fig`` atomically (format from the suffix, png by default).

    :param fig: the figure
    :param path: destination
    :param dpi: resolution
    """
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=path.suffix.lstrip(".") or "png")


__all__ = [
    "CARTPOLE_SOLVED",
    "FIGURES",
    "FigureEntry",
    "byzantine_cartpole_summary",
    "byzantine_sagin_summary",
    "curve_mean_std",
    "early_slope",
    "fig_byzantine_cartpole",
    "fig_byzantine_sagin",
    "fig_cv_sd",
    "fig_grad_distance",
    "fig_median_worst",
    "fig_slope_std_scatter",
    "fig_system_model",
    "fig_threshold_table",
    "fig_training_mean_std",
    "fig_validation_rate",
    "final_std",
    "first_reaching",
    "honest_reward",
    "per_node_traces",
    "plot_figure",
    "save_figure",
    "slope_std_points",
    "threshold_table",
    "validation_summary",
]
