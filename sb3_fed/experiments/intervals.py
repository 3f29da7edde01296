"""Bootstrap intervals over seeds: how the claims of docs/results.md are decided.

A claim such as "FedPG-AP validates above FedPG-NP" is decided on the runs' per-seed figures (one
number per training seed, e.g. the validated rate of the run's policies), not on one run:

- :func:`bootstrap_interval`: the percentile bootstrap interval of a statistic (default the mean)
  of one method's seeds;
- :func:`difference_interval`: the same for the difference of two methods' statistics, each
  method's seeds resampled on their own (the runs of two methods are independent trainings);
- :attr:`Interval.decision`: ``">"`` if the interval lies above 0, ``"<"`` if below, else
  ``"undecided"``: 5 seeds cannot tell the two apart at that level.

With n seeds the bootstrap has at most C(2n - 1, n) distinct resamples (126 for 5), so an interval
over 5 seeds is coarse; it says when 5 seeds are not enough, which is what the report needs.
Resampling is vectorized: one (resamples, n) index draw.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

#: statistic(values of shape (resamples, n), axis=-1) -> (resamples,)
Statistic = Callable[..., np.ndarray]


@dataclass(frozen=True)
class Interval:
    """A point estimate and its two-sided bootstrap interval at ``level``."""

    estimate: float
    low: float
    high: float
    level: float

    @property
    def decision(self) -> str:
        """``">"`` (above 0), ``"<"`` (below 0) or ``"undecided"`` (the interval holds 0)."""
        if self.low > 0:
            return ">"
        if self.high < 0:
            return "<"
        return "undecided"


def _check(values: Sequence[float] | np.ndarray, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64).ravel()
    if array.size < 2:
        raise ValueError(f"{name} needs at least 2 values (one per seed), got {array.size}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {array.tolist()}")
    return array


def _check_options(level: float, n_resamples: int) -> None:
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    if isinstance(n_resamples, bool) or not isinstance(n_resamples, int | np.integer) or n_resamples < 100:
        raise ValueError(f"n_resamples must be an integer >= 100, got {n_resamples!r}")


def _resample(values: np.ndarray, n_resamples: int, rng: np.random.Generator) -> np.ndarray:
    return values[rng.integers(0, values.size, size=(n_resamples, values.size))]


def _interval(estimate: float, samples: np.ndarray, level: float) -> Interval:
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(samples, [tail, 1.0 - tail])
    return Interval(float(estimate), float(low), float(high), float(level))


def bootstrap_interval(
    values: Sequence[float] | np.ndarray,
    statistic: Statistic = np.mean,
    level: float = 0.95,
    n_resamples: int = 10_000,
    seed: int = 0,
) -> Interval:
    """Percentile bootstrap interval of ``statistic`` over one method's seeds.

    :param values: one figure per seed (>= 2)
    :param statistic: reduces the last axis (``np.mean``, ``np.median``)
    :param level: the interval's coverage, in (0, 1)
    :param n_resamples: bootstrap resamples (>= 100)
    :param seed: seeds the resampling, so a report repeats exactly
    """
    values = _check(values, "values")
    _check_options(level, n_resamples)
    rng = np.random.default_rng(seed)
    samples = statistic(_resample(values, n_resamples, rng), axis=-1)
    return _interval(statistic(values), samples, level)


def difference_interval(
    a: Sequence[float] | np.ndarray,
    b: Sequence[float] | np.ndarray,
    statistic: Statistic = np.mean,
    level: float = 0.95,
    n_resamples: int = 10_000,
    seed: int = 0,
) -> Interval:
    """Percentile bootstrap interval of ``statistic(a) - statistic(b)``, each side resampled on its own.

    :param a: the first method's figures, one per seed (>= 2)
    :param b: the second method's (>= 2; the counts may differ)
    :param statistic: reduces the last axis
    :param level: the interval's coverage, in (0, 1)
    :param n_resamples: bootstrap resamples (>= 100)
    :param seed: seeds the resampling
    """
    a, b = _check(a, "a"), _check(b, "b")
    _check_options(level, n_resamples)
    rng = np.random.default_rng(seed)
    samples = statistic(_resample(a, n_resamples, rng), axis=-1) - statistic(
        _resample(b, n_resamples, rng), axis=-1
    )
    return _interval(statistic(a) - statistic(b), samples, level)


__all__ = ["Interval", "Statistic", "bootstrap_interval", "difference_interval"]
