"""The paper's evaluation (Sec. V) from one runner: experiments, results, validation, figures.

- :mod:`sb3_fed.experiments.grid`: every experiment declared once (:data:`EXPERIMENTS`), the
  budgets ``paper`` / ``quick`` / ``test`` (:data:`BUDGETS`) and :class:`RunSpec`.
- :mod:`sb3_fed.experiments.runner`: runs them into ``DIR/EXPERIMENT/RUN_ID/`` (config, per-epoch
  metrics, checkpoint, model, DONE), skips finished runs, resumes unfinished ones exactly,
  in parallel processes.
- :mod:`sb3_fed.experiments.validation`: the validation of Sec. V.D (Figs. 13-14) and the
  system-model statistics (Figs. 2-3).
- :mod:`sb3_fed.experiments.figures`: one function per paper figure, reading only stored results
  (:data:`~sb3_fed.experiments.figures.FIGURES`).

From the command line: ``sagin-fed run EXPERIMENT --budget quick --out results --workers 2``,
then ``sagin-fed plot fig5 --results results``.
"""

from sb3_fed.experiments.grid import (
    BUDGETS,
    CONFIG_VERSION,
    EXPERIMENTS,
    METHODS,
    Budget,
    Experiment,
    RunSpec,
    get_budget,
    get_experiment,
)
from sb3_fed.experiments.runner import (
    ResultsMismatchError,
    RunFailedError,
    RunResult,
    load_runs,
    read_metrics,
    run_all,
    run_experiment,
    run_one,
)

__all__ = [
    "BUDGETS",
    "CONFIG_VERSION",
    "EXPERIMENTS",
    "METHODS",
    "Budget",
    "Experiment",
    "ResultsMismatchError",
    "RunFailedError",
    "RunResult",
    "RunSpec",
    "get_budget",
    "get_experiment",
    "load_runs",
    "read_metrics",
    "run_all",
    "run_experiment",
    "run_one",
]
