"""The paper's evaluation (Sec. V) from one runner: experiments, results, validation, figures.

- :mod:`sb3_fed.experiments.grid`: every experiment declared once (:data:`EXPERIMENTS`), the
  budgets ``paper`` / ``quick`` / ``test`` (:data:`BUDGETS`) and :class:`RunSpec`.
- :mod:`sb3_fed.experiments.results`: the results folder ``DIR/EXPERIMENT/RUN_ID/`` (config,
  per-epoch metrics, checkpoint, model, DONE), the manifest, :func:`load_runs`.
- :mod:`sb3_fed.experiments.models`: a run's federation and model; loading a stored model;
  :func:`make_model`, a model with a shipped hyperparameter file's settings.
- :mod:`sb3_fed.experiments.training`: one run (:func:`run_one`), skipped once finished, resumed
  exactly from its checkpoint.
- :mod:`sb3_fed.experiments.runner`: an experiment's runs on a backend (``local`` processes or
  ``ray``), :func:`run_experiment`, :func:`run_all`.
- :mod:`sb3_fed.experiments.validation`: the validation of Sec. V.D (Figs. 13-14) and the
  system-model statistics (Figs. 2-3).
- :mod:`sb3_fed.experiments.figures`: one function per paper figure, reading only stored results
  (:data:`~sb3_fed.experiments.figures.FIGURES`).

From the command line: ``sagin-fed run EXPERIMENT --budget quick --out results --workers 2``,
then ``sagin-fed plot fig5 --results results``.

The names below are imported on first use (PEP 562 ``__getattr__``), for speed and not to break
an import cycle: ``import sb3_fed.experiments.grid`` (what ``sagin-fed --help`` needs) then does
not import torch through the runner.
"""

from __future__ import annotations

from sb3_fed.lazy_exports import lazy_exports

#: public name -> the module that defines it
_EXPORTS = {
    "BUDGETS": "sb3_fed.experiments.grid",
    "CONFIG_VERSION": "sb3_fed.experiments.grid",
    "EXPERIMENTS": "sb3_fed.experiments.grid",
    "METHODS": "sb3_fed.experiments.grid",
    "Budget": "sb3_fed.experiments.grid",
    "Experiment": "sb3_fed.experiments.grid",
    "RunSpec": "sb3_fed.experiments.grid",
    "get_budget": "sb3_fed.experiments.grid",
    "get_experiment": "sb3_fed.experiments.grid",
    "ResultsMismatchError": "sb3_fed.experiments.results",
    "RunFailedError": "sb3_fed.experiments.results",
    "RunResult": "sb3_fed.experiments.results",
    "load_runs": "sb3_fed.experiments.results",
    "make_model": "sb3_fed.experiments.models",
    "read_metrics": "sb3_fed.experiments.results",
    "run_one": "sb3_fed.experiments.training",
    "run_all": "sb3_fed.experiments.runner",
    "run_experiment": "sb3_fed.experiments.runner",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
