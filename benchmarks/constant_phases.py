"""FedPG-AP epoch time with a constant phase vector: the one-row shortcuts against the per-row path, in one run.

With ``FedPolicy(phase_logits="constant")`` (``tuned-beyond-paper``'s options) every row of the head
holds the same phase logits. The sampling then computes their softmax and cdf once per node and
step and the closed-form head gradient their sigmoid, log-softmax and softmax once per node, as
``StackedMLP.constant_phase_logits`` says.
The per-row path is what both did before: the same values, bit for bit, computed on every row.

The model is ``make_model("fedpg-ap", hparams="tuned-beyond-paper")`` at the paper budget (5 nodes,
B in [60, 70], b = 32, 1024-512-256, M = 120, C = 50, T = 30). Each timed run first trains one
untimed epoch's traces, then ``--traces`` traces; the two paths take turns for ``--repeats`` runs,
and the figures are medians. Torch uses one thread, as the runner's workers do.

Usage::

    python benchmarks/constant_phases.py            # about 3 minutes on a free 2-core machine
    python benchmarks/constant_phases.py --quick    # about 40 seconds

Prints a table, then as its last line one JSON object with the figures.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Iterator
from contextlib import contextmanager

import torch as th

from sb3_fed.experiments import make_model
from sb3_fed.stacked import StackedMLP


@contextmanager
def per_row_path() -> Iterator[None]:
    """Both shortcuts off: the stacked policies report no constant phase logits, so sampling and
    the head gradient take their per-row path."""
    shortcut = StackedMLP.constant_phase_logits
    StackedMLP.constant_phase_logits = property(lambda self: False)  # type: ignore[method-assign]
    try:
        yield
    finally:
        StackedMLP.constant_phase_logits = shortcut  # type: ignore[method-assign]


def seconds_per_run(traces: int, warm_up: int) -> float:
    """Wall time of ``traces`` traces of a fresh model after ``warm_up`` untimed ones."""
    model = make_model("fedpg-ap", hparams="tuned-beyond-paper", seed=0)
    model.learn(total_traces=warm_up)
    start = time.perf_counter()
    model.learn(total_traces=traces, reset_num_timesteps=False)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--traces", type=int, default=1600, help="timed traces per run (default 1,600)")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per path (default 3)")
    parser.add_argument("--quick", action="store_true", help="800 traces, 1 repeat")
    args = parser.parse_args()
    traces, repeats = (800, 1) if args.quick else (args.traces, args.repeats)
    th.set_num_threads(1)
    times: dict[str, list[float]] = {"one row": [], "per row": []}
    for _ in range(repeats):
        times["one row"].append(seconds_per_run(traces, 400))
        with per_row_path():
            times["per row"].append(seconds_per_run(traces, 400))
    median = {path: statistics.median(values) for path, values in times.items()}
    ratio = median["per row"] / median["one row"]
    print(
        f"FedPG-AP, tuned-beyond-paper, paper budget: {traces:,} timed traces per run, {repeats} run(s) per path"
    )
    print("| path | seconds per 1,000 traces (median) | runs (s) |")
    print("|---|---:|---|")
    for path, values in times.items():
        runs = ", ".join(f"{v:.1f}" for v in values)
        print(f"| {path} | {1000 * median[path] / traces:.2f} | {runs} |")
    print(f"speed-up of the one-row shortcuts: {ratio:.2f}x")
    record = {
        "benchmark": "constant_phases",
        "traces": traces,
        "repeats": repeats,
        "seconds_per_1000_traces": {path: 1000 * value / traces for path, value in median.items()},
        "speedup": ratio,
    }
    print(json.dumps(record))


if __name__ == "__main__":
    main()
