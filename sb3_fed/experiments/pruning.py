"""The study's pruner (``sagin-fed tune``, docs/tuning.md): whole seeds only, against the best trial.

A trial trains one run per tuning seed. What the study measured on the paper budget decides the
rule (docs/tuning.md, "Pruning"):

- a run's early validations do not predict its end (85 kbps after 5,000 traces, 544 at the end),
  so a trial is judged only on the final validations of the seeds it has finished;
- the tuning federations differ far more than the trials (the same settings gave 771, 258 and
  43 kbps on seeds 100-102), so a trial below the median after one or two seeds may still be the
  best over three: the rule stops only a trial that is far behind, a share of the best.

A trial that has finished ``k`` seeds is pruned when the mean of its ``k`` final rates is below
``share`` times the best mean over the same first ``k`` seeds among the finished (complete or
pruned) trials, once ``n_startup_trials`` trials are complete. This module needs Optuna (the
``[tune]`` extra); :mod:`sb3_fed.experiments.tuning` imports it only when a study runs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import optuna
from optuna.trial import FrozenTrial, TrialState

from sb3_fed.common.checks import check_float, check_int


def share_of_best(rates: Sequence[float], others: Sequence[Sequence[float]], share: float) -> bool:
    """Whether a trial with final rates ``rates`` (one per finished seed) is below the share of the best.

    :param rates: the trial's final rates, in seed order (``k`` of them, ``k >= 1``)
    :param others: the finished trials' final rates, in the same seed order; those with fewer than
        ``k`` seeds are not compared
    :param share: the share of the best mean over the first ``k`` seeds, in (0, 1]
    :return: True to prune
    """
    k = len(rates)
    means = [float(np.mean(other[:k])) for other in others if len(other) >= k] if k else []
    if not means:
        return False
    return float(np.mean(rates)) < share * max(means)


class ShareOfBestPruner(optuna.pruners.BasePruner):
    """
    Prune a trial whose mean final rate over its finished seeds is below a share of the best trial's.

    :param seed_rates: ``trial -> its final rates in seed order`` (the finished seeds only)
    :param share: the share of the best mean, in (0, 1]; 0.5 by default
    :param n_startup_trials: complete trials before any trial is pruned
    """

    def __init__(
        self,
        seed_rates: Callable[[FrozenTrial], list[float]],
        share: float = 0.5,
        n_startup_trials: int = 4,
    ) -> None:
        self.seed_rates = seed_rates
        self.share = check_float("prune_share", share, 0.0, 1.0, low_open=True)
        self.n_startup_trials = check_int("n_startup_trials", n_startup_trials, low=0)

    def prune(self, study: optuna.Study, trial: FrozenTrial) -> bool:
        rates = self.seed_rates(trial)
        if not rates:
            return False
        finished = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.PRUNED))
        if sum(t.state == TrialState.COMPLETE for t in finished) < self.n_startup_trials:
            return False
        others = [self.seed_rates(t) for t in finished if t.number != trial.number]
        return share_of_best(rates, others, self.share)


__all__ = ["ShareOfBestPruner", "share_of_best"]
