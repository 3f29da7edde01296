"""sagin-fed as a user meets it: Ctrl-C, missing folders, progress totals, start-up, program names, layout."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sb3_fed.cli import main, table
from sb3_fed.experiments import training
from sb3_fed.experiments.grid import EXPERIMENTS, RunSpec

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("torch", "stable_baselines3", "matplotlib", "ray", "flwr")


def _python(code: str) -> str:
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120, check=True
    )
    return result.stdout.strip()


def _loaded(code: str) -> set[str]:
    names = _python(f"import sys\n{code}\nprint(' '.join(sorted(sys.modules)))").split()
    return {name for name in HEAVY if name in names}


def test_help_imports_nothing_heavy_of_its_own():
    # The parser needs only the experiment names. Whatever `import sb3_fed` itself loads (its
    # __init__ exports FedPG) is the floor; --help must add nothing to it.
    floor = _loaded("import sb3_fed, sb3_fed.common")
    helped = _loaded("from sb3_fed.cli import build_parser\nbuild_parser().format_help()")
    assert helped <= floor, f"--help imports {sorted(helped - floor)}"
    assert not helped & {"matplotlib", "ray", "flwr"}


def _sigint_default() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_prints_one_line_and_exits_130(tmp_path):
    out = tmp_path / "out"
    argv = ["train", "--budget", "test", "--traces", "200000", "--out", str(out), "--no-progress"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
    process = subprocess.Popen(
        [sys.executable, "-m", "sb3_fed.cli", *argv],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # as a terminal starts it: a suite launched in the background of a non-interactive shell
        # (`bash .ci/run &`) inherits SIGINT ignored, and Python then installs no handler for it
        preexec_fn=_sigint_default,
    )
    metrics = out / "train" / "fedpg-ap_seed0" / "metrics.csv"
    deadline = time.monotonic() + 90
    while not metrics.exists() and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.2)
    assert metrics.exists(), "the run did not start"
    process.send_signal(signal.SIGINT)
    try:
        _, err = process.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        process.kill()
        out, err = process.communicate()
        pytest.fail(f"no exit 60 s after SIGINT; stdout:\n{out}\nstderr:\n{err}")
    assert process.returncode == 130
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert lines[-1] == (
        "sagin-fed train: interrupted; rerun the same command to resume: sagin-fed " + " ".join(argv)
    )
    assert sum("interrupted" in line for line in lines) == 1


def test_a_missing_results_folder_is_an_error(tmp_path, capsys):
    missing = tmp_path / "DOES_NOT_EXIST"
    assert main(["plot", "all", "--results", str(missing)]) == 2
    err = capsys.readouterr().err
    assert f"results folder {missing} does not exist" in err and "sagin-fed run EXPERIMENT" in err
    assert not missing.exists()
    (tmp_path / "empty").mkdir()
    assert main(["plot", "all", "--results", str(tmp_path / "empty")]) == 2
    assert "no figure could be drawn" in capsys.readouterr().err


class _Bar:
    """Stands in for tqdm: records the total and the position."""

    def __init__(self, total: int, initial: int = 0, **kwargs) -> None:
        self.total, self.n = total, initial
        self.seen: list[tuple[int, int]] = []

    def update(self, k: int) -> None:
        self.n += k
        self.seen.append((self.n, self.total))

    def close(self) -> None:
        pass


def test_the_traces_bar_never_passes_its_total(tmp_path, monkeypatch):
    bars: list[_Bar] = []
    monkeypatch.setattr(training, "tqdm", lambda **kw: bars.append(_Bar(**kw)) or bars[-1])
    spec = RunSpec.from_budget("fedpg-ap", "test", total_traces=60, experiment="bar")
    result = training.run_one(spec, tmp_path / "run", progress=True)
    (bar,) = bars
    assert result.traces > 60  # the last epoch overshoots the budget ...
    assert all(n <= total for n, total in bar.seen)  # ... and the bar's total follows it
    assert bar.n == bar.total == result.traces


@pytest.mark.parametrize("columns", [60, 100])
def test_list_fits_the_terminal(columns, monkeypatch, capsys):
    monkeypatch.setenv("COLUMNS", str(columns))
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert all(len(line) <= columns for line in out.splitlines())
    rows = [line for line in out.splitlines() if line.startswith("  training_comparison")]
    assert rows, out
    # the figures of the first row end before its description starts
    figures = ", ".join(EXPERIMENTS["training_comparison"].figures)
    if columns >= 100:
        assert rows[0].index(figures) + len(figures) + 2 <= rows[0].index("FedPG-AP vs")
    else:  # too narrow for three columns: the description goes below its row
        assert rows[0].rstrip().endswith(figures)


def test_table_aligns_and_wraps():
    text = table([("a", "first", "one two three four five six"), ("long-name", "x", "short")], width=40)
    lines = text.splitlines()
    starts = {lines[0].index("one"), lines[-1].index("short")}
    assert len(starts) == 1  # one column for every row's last cell
    assert all(len(line) <= 40 for line in lines) and len(lines) == 3
    narrow = table([("name", "x" * 30, "a description of several words")], width=40).splitlines()
    assert narrow[0].strip() == "name  " + "x" * 30 and narrow[1].startswith("      a description")


@pytest.mark.parametrize(
    ("module", "prog"), [("sb3_fed.demo", "python -m sb3_fed.demo"), ("sb3_fed.cli", "sagin-fed")]
)
def test_program_names_and_no_markup_in_help(module, prog):
    text = subprocess.run(
        [sys.executable, "-m", module, "--help"], cwd=ROOT, capture_output=True, text=True, timeout=120
    ).stdout
    assert text.startswith(f"usage: {prog} ")
    assert "``" not in text and ".py" not in text.splitlines()[0]
