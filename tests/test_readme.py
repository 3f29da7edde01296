"""The README's commands, run in order as written, scaled to the test budget.

Every ``bash`` block of README.md is read line by line. Each command must be classified here:
the ``sagin-fed`` and ``sagin-envs`` commands run in-process (through their ``main``), with
the budget scaled down by :data:`TEST_BUDGET` (``--budget quick`` -> ``test``, fewer
episodes) and the results folder moved to a temporary one; the ``make`` commands are skipped
with the reason given in :data:`SKIPPED`. A new command in the README fails this test until
it is classified. The environment quickstart (a Python block) runs as written.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"

#: commands not run here, and why
SKIPPED = {
    "make demo": "trains for about 30 s at the paper's network: run by `make demo` itself",
    "make test": "is the test suite itself",
}
#: argument -> its value at the test budget (the README's commands scaled to seconds)
TEST_BUDGET = {("--budget", "quick"): ("--budget", "test")}
#: options appended at the test budget, per command (fewer Monte Carlo runs; same code path)
TEST_OPTIONS = {
    ("sagin-fed", "evaluate"): ["--runs", "4"],
    ("sagin-envs", "reference-table"): ["--episodes", "2"],
}


def blocks(language: str) -> list[str]:
    """The README's fenced code blocks in ``language``, in order."""
    return re.findall(rf"```{language}\n(.*?)```", README.read_text(), flags=re.S)


def commands() -> list[str]:
    """Every command line of the README's bash blocks, without its comment."""
    lines = []
    for block in blocks("bash"):
        for line in block.splitlines():
            line = re.split(r"\s+#", line, maxsplit=1)[0].strip()
            if line:
                lines.append(line)
    return lines


def scaled(argv: list[str], results: Path) -> list[str]:
    """``argv`` at the test budget, its results folder moved under ``results``."""
    out = []
    i = 0
    while i < len(argv):
        pair = tuple(argv[i : i + 2])
        if pair in TEST_BUDGET:
            out += TEST_BUDGET[pair]
            i += 2
            continue
        arg = argv[i]
        out.append(str(results / arg) if arg.startswith("results/") else arg)
        i += 1
    return out + TEST_OPTIONS.get(tuple(argv[:2]), [])


def test_the_readme_has_commands_and_every_one_is_classified():
    lines = commands()
    assert any(line.startswith(".venv/bin/sagin-fed run") for line in lines)
    for line in lines:
        program = line.split()[0]
        assert line in SKIPPED or program in (".venv/bin/sagin-fed", ".venv/bin/sagin-envs"), (
            f"README command {line!r} is neither run nor skipped by tests/test_readme.py"
        )


def test_the_readme_commands_run_in_order(tmp_path, monkeypatch, capsys):
    from sagin_envs.__main__ import main as sagin_envs_main
    from sb3_fed.cli import main as sagin_fed_main

    monkeypatch.chdir(tmp_path)  # nothing lands in the checkout
    programs = {".venv/bin/sagin-fed": sagin_fed_main, ".venv/bin/sagin-envs": sagin_envs_main}
    ran = []
    for line in commands():
        if line in SKIPPED:
            continue
        program, *argv = shlex.split(line)
        name = Path(program).name
        status = programs[program](scaled([name, *argv], tmp_path)[1:])
        out = capsys.readouterr()
        assert status == 0, f"{line!r} exited {status}:\n{out.err[-2000:]}"
        ran.append((line, out.out))
    outputs = dict(ran)
    run = next(line for line in outputs if " run " in line)
    assert "training_comparison: " in outputs[run] and "trained" in outputs[run]
    plot = next(line for line in outputs if " plot " in line)
    assert (tmp_path / "results" / "mine" / "figures" / "fig5.png").stat().st_size > 1000, outputs[plot]
    evaluate = next(line for line in outputs if " evaluate " in line)
    assert "| fedpg-ap | all |" in outputs[evaluate] and "| aligned-hover |" in outputs[evaluate]


def test_the_environment_quickstart_runs_as_written(capsys):
    (source,) = [block for block in blocks("python") if 'gym.make("SAGIN-Hotspot-v0"' in block]
    namespace: dict = {}
    exec(compile(source, "README.md (environment quickstart)", "exec"), namespace)
    assert "kbps" in capsys.readouterr().out
    assert namespace["vec"].num_envs == 325
    assert namespace["reward"] >= 0.0


def test_the_federated_quickstart_runs_as_written(tmp_path, monkeypatch):
    """The training quickstart as written, its 30,000 traces cut to one epoch (the same calls)."""
    (source,) = [block for block in blocks("python") if "make_model(" in block]
    assert "total_traces=30_000" in source
    monkeypatch.chdir(tmp_path)  # model.save writes fedpg_ap.zip here
    namespace: dict = {}
    short = source.replace("total_traces=30_000", "total_traces=1")
    exec(compile(short, "README.md (federated quickstart)", "exec"), namespace)
    from sb3_fed.experiments import hparams as hp

    shipped = hp.settings_for(hp.load("tuned"), "paper")["fedpg-ap"]
    trained = namespace["FedPG"].load(tmp_path / "fedpg_ap.zip")
    assert trained.learning_rate == shipped["learning_rate"] and trained.gamma == shipped["gamma"]
    assert trained.num_traces > 0
    assert namespace["fed"].make_env(0).action_space.contains(namespace["action"])
    assert namespace["model"].learning_rate == 1e-3  # the constructor's own default: untuned


def _result_table(text: str) -> str:
    """The rows of the README's result table (policy, mean rate in kbps)."""
    (table,) = re.findall(r"\| policy \| mean rate \(kbps\) \|\n\|---\|---:\|\n((?:\|.*\|\n)+)", text)
    return table


def test_the_readme_is_a_front_page():
    text = README.read_text()
    assert len(text.splitlines()) <= 125
    assert "DESIGN.md" not in text and 'arxiv.org/"' not in text
    # the result table: six rows, one unit, one named protocol
    assert len(_result_table(text).strip().splitlines()) == 6
    assert "100 fresh environments" in text and "deterministic policies" in text


def _stored_rate(folder: str, policy: str) -> float:
    """The validated rate over all nodes of ``policy`` in a committed grid's ``validation/summary.csv``."""
    from sb3_fed.experiments.figures import validation_summary

    (row,) = [
        r
        for r in validation_summary(ROOT / "results" / folder)
        if r["policy"] == policy and r["node"] == "all"
    ]
    return row["mean_rate_kbps"]


def test_the_result_table_is_the_committed_validations():
    """Every measured row of the README's table is the committed validation it names, to its printed digit."""
    table = _result_table(README.read_text())
    rows = dict(re.findall(r"\| (.+?) \| (?:about )?([\d,.]+) \|", table))
    stored = {
        "random actions": _stored_rate("paper", "random"),
        "the default `tuned`": _stored_rate("paper-tuned", "fedpg-ap"),
        "options beyond the paper": _stored_rate("paper-beyond-offset", "fedpg-ap"),
        "aligned-hover": _stored_rate("paper", "aligned-hover"),
        "CSI oracle": _stored_rate("paper", "csi-oracle"),
    }
    for needle, rate in stored.items():
        (value,) = [v for label, v in rows.items() if needle in label]
        assert float(value.replace(",", "")) == pytest.approx(rate, abs=0.05), needle


@pytest.mark.parametrize(
    "path", [*sorted(str(p.relative_to(ROOT)) for p in ROOT.glob("docs/**/*.md")), "README.md"]
)
def test_relative_links_resolve(path):
    file = ROOT / path
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", file.read_text()):
        if "://" in target:
            continue
        assert (file.parent / target).exists(), f"{path} links to {target}, which does not exist"
