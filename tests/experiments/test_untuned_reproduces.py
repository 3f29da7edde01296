"""`--hparams untuned` reproduces a stored quick-budget run: same config hash, same metrics.csv."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from sb3_fed.experiments import hparams as hp
from sb3_fed.experiments.grid import EXPERIMENTS
from sb3_fed.experiments.results import CONFIG_FILE, METRICS_FILE, WALL_CLOCK_COLUMNS, read_run_config
from sb3_fed.experiments.training import run_one

ROOT = Path(__file__).resolve().parents[2]
STORED = ROOT / "results" / "quick" / "training_comparison" / "fedpg-ap_seed0"


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return [
            {k: v for k, v in row.items() if k not in WALL_CLOCK_COLUMNS} for row in csv.DictReader(handle)
        ]


@pytest.mark.skipif(not (STORED / CONFIG_FILE).exists(), reason="no stored quick results in this checkout")
def test_untuned_spec_is_the_stored_runs():
    settings = hp.settings_for(hp.load("untuned"), "quick")
    spec = EXPERIMENTS["training_comparison"].runs("quick", [0], settings=settings)[0]
    assert spec.run_id == STORED.name
    assert spec.config_hash() == read_run_config(STORED).config_hash()


#: the machine that made the stored run: a run reproduces bit for bit only on a CPU of the same
#: vendor and ATen vector capability (MKL's and ATen's kernels differ between them)
REFERENCE_MACHINE = {"vendor": "AuthenticAMD", "capability": "AVX2"}
#: across CPUs: each float column within this share of its largest stored magnitude (measured on an
#: Intel Xeon with AVX-512 against the stored AMD EPYC run: at most 0.45 %, local_loss)
CROSS_MACHINE_SHARE = 0.02


def this_machine() -> dict[str, str]:
    import torch

    vendor = ""
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("vendor_id"):
                vendor = line.split(":", 1)[1].strip()
                break
    return {"vendor": vendor, "capability": torch.backends.cpu.get_cpu_capability()}


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def assert_close_rows(got: list[dict[str, str]], want: list[dict[str, str]], share: float) -> None:
    """Same columns, rows and empty cells; text and integer cells equal; floats within ``share`` of the column's scale."""
    assert len(got) == len(want)
    assert list(got[0]) == list(want[0])
    for column in want[0]:
        cells = [row[column] for row in want]
        numbers = [_number(cell) for cell in cells if cell != ""]
        if any(v is None for v in numbers) or all(v.is_integer() for v in numbers):
            assert [row[column] for row in got] == cells, column
            continue
        scale = max(abs(v) for v in numbers)
        for epoch, (row, cell) in enumerate(zip(got, cells, strict=True), start=1):
            if cell == "" or row[column] == "":
                assert row[column] == cell, (column, epoch)
                continue
            assert abs(float(row[column]) - float(cell)) <= share * scale + 1e-12, (
                column,
                epoch,
                row[column],
                cell,
            )


@pytest.mark.slow
@pytest.mark.skipif(not (STORED / METRICS_FILE).exists(), reason="no stored quick results in this checkout")
def test_untuned_reproduces_the_stored_metrics(tmp_path):
    """Train results/quick/training_comparison/fedpg-ap_seed0 again under `--hparams untuned`.

    Bit for bit on a machine like the one that made it (:data:`REFERENCE_MACHINE`); on another
    CPU every integer and text cell equal (epochs, traces, median nodes, partitions) and every float
    within :data:`CROSS_MACHINE_SHARE` of its column's scale. The stored run is (re)generated, one
    torch thread, with::

        rm -rf results/quick/training_comparison/fedpg-ap_seed0
        OMP_NUM_THREADS=1 sagin-fed run training_comparison --budget quick --seeds 2 \\
            --hparams untuned --out results/quick --workers 1
    """
    import torch

    torch.set_num_threads(1)
    settings = hp.settings_for(hp.load("untuned"), "quick")
    spec = EXPERIMENTS["training_comparison"].runs("quick", [0], settings=settings)[0]
    run_one(spec, tmp_path / spec.run_id)
    got, want = _rows(tmp_path / spec.run_id / METRICS_FILE), _rows(STORED / METRICS_FILE)
    if this_machine() == REFERENCE_MACHINE:
        assert got == want
    else:
        assert_close_rows(got, want, CROSS_MACHINE_SHARE)


def test_the_cross_machine_comparison_catches_other_settings():
    """The tolerance separates a CPU's rounding from a change of settings (a 1 % step in a float column)."""
    want = [{"epoch": "1", "loss": "2.0", "node": "3"}, {"epoch": "2", "loss": "-1.5", "node": "1"}]
    want.append({"epoch": "3", "loss": "", "node": "2"})  # a column with an empty cell: the master's loss

    def shifted(step: float) -> list[dict[str, str]]:
        return [dict(r, loss=str(float(r["loss"]) + step) if r["loss"] else "") for r in want]

    assert_close_rows(shifted(0.01), want, 0.02)  # 0.5 % of the column's scale, 2.0
    with pytest.raises(AssertionError, match="loss"):
        assert_close_rows(shifted(0.05), want, 0.02)  # 2.5 %
    with pytest.raises(AssertionError, match="loss"):
        assert_close_rows([dict(r, loss="0.0") for r in want], want, 0.02)  # an empty cell filled
    with pytest.raises(AssertionError, match="node"):
        assert_close_rows([dict(r, node="0") for r in want], want, 0.02)
