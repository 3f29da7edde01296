"""Every tutorial notebook runs end to end at the quick budget (slow tier).

Each ``tutorials/*.ipynb`` is executed with nbclient in a temporary working directory under
``SB3_FED_BUDGET=quick``; any cell error fails its test. The kernel is this interpreter:
a kernelspec pointing at ``sys.executable`` is written to a temporary folder for the test, so
neither a user's own ``python3`` kernelspec nor the ``python`` on PATH can pick another
environment (on a fresh clone only ``.venv`` exists).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

from jupyter_client.kernelspec import KernelSpecManager  # noqa: E402
from jupyter_client.manager import KernelManager  # noqa: E402

TUTORIALS = Path(__file__).resolve().parents[2] / "tutorials"
NOTEBOOKS = sorted(TUTORIALS.glob("*.ipynb"))
#: notebooks that need the scale-out extras: run by `make test-scale` (markers ray, flower), not `make test-slow`
SCALE_OUT = {"07_scaling_out"}
KERNEL_NAME = "sb3-fed-tutorials"
#: seconds per cell; a notebook should take well under 2 minutes at the quick budget on 2 cores
CELL_TIMEOUT = 300


@pytest.fixture(scope="module")
def kernel_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A kernelspec running ``sys.executable -m ipykernel_launcher`` (this venv's ipykernel)."""
    root = tmp_path_factory.mktemp("kernels")
    spec = root / KERNEL_NAME
    spec.mkdir()
    argv = [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"]
    spec.joinpath("kernel.json").write_text(
        json.dumps({"argv": argv, "display_name": "sb3-fed tests", "language": "python"})
    )
    return root


def test_notebooks_are_found() -> None:
    assert NOTEBOOKS, f"no notebooks in {TUTORIALS}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_is_stored_without_outputs(path: Path) -> None:
    notebook = nbformat.read(path, as_version=4)
    for index, cell in enumerate(notebook.cells):
        if cell.cell_type == "code":
            assert not cell.outputs and cell.execution_count is None, (
                f"cell {index} of {path.name} has outputs"
            )


def _runnable(path: Path) -> Any:
    if path.stem in SCALE_OUT:
        return pytest.param(path, marks=[pytest.mark.ray, pytest.mark.flower], id=path.stem)
    return pytest.param(path, id=path.stem)


def test_scale_out_notebooks_exist() -> None:
    assert SCALE_OUT <= {p.stem for p in NOTEBOOKS}


@pytest.mark.slow
@pytest.mark.parametrize("path", [_runnable(p) for p in NOTEBOOKS])
def test_notebook_runs_at_quick_budget(
    path: Path, kernel_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("SB3_FED_BUDGET", "quick")
    # CI sets MPLBACKEND=Agg; a notebook kernel should use its inline backend, as for a user
    monkeypatch.delenv("MPLBACKEND", raising=False)
    for variable in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        monkeypatch.setenv(variable, "1")
    monkeypatch.setenv("FLWR_TELEMETRY_ENABLED", "0")
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    monkeypatch.chdir(tmp_path)

    notebook = nbformat.read(path, as_version=4)
    manager = KernelManager(
        kernel_name=KERNEL_NAME, kernel_spec_manager=KernelSpecManager(kernel_dirs=[str(kernel_dir)])
    )
    client = nbclient.NotebookClient(
        notebook,
        km=manager,
        timeout=CELL_TIMEOUT,
        allow_errors=False,
        resources={"metadata": {"path": str(tmp_path)}},
    )
    start = time.perf_counter()
    # raises CellExecutionError, naming the cell, on the first error; cleanup_kc: shut the kernel
    # down afterwards even though the client did not create its manager
    client.execute(cleanup_kc=True)
    print(f"{path.name}: {time.perf_counter() - start:.1f} s at the quick budget")
    errors = [o for cell in notebook.cells for o in cell.get("outputs", []) if o.output_type == "error"]
    assert not errors
