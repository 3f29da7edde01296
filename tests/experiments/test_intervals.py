"""Bootstrap intervals over seeds (sb3_fed.experiments.intervals)."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_fed.experiments.intervals import Interval, bootstrap_interval, difference_interval


def test_two_values_give_the_whole_range_by_hand():
    # resamples of [0, 1] have means 0, 0.5 or 1 with probabilities 1/4, 1/2, 1/4
    ci = bootstrap_interval([0.0, 1.0], n_resamples=20_000)
    assert (ci.estimate, ci.low, ci.high, ci.level) == (0.5, 0.0, 1.0, 0.95)
    narrow = bootstrap_interval([0.0, 1.0], level=0.4, n_resamples=20_000)  # 30 % / 70 % quantiles
    assert (narrow.low, narrow.high) == (0.5, 0.5)


def test_constant_values_have_a_point_interval():
    ci = bootstrap_interval([3.0] * 5)
    assert (ci.estimate, ci.low, ci.high) == (3.0, 3.0, 3.0)


def test_median_statistic():
    ci = bootstrap_interval([1.0, 2.0, 100.0], statistic=np.median)
    assert ci.estimate == 2.0 and ci.low == 1.0 and ci.high == 100.0


def test_separated_methods_are_decided_and_overlapping_ones_are_not():
    ci = difference_interval([10.0, 11.0, 12.0], [0.0, 1.0, 2.0])
    assert ci.estimate == pytest.approx(10.0)
    assert 8.0 <= ci.low <= ci.high <= 12.0  # the extreme resamples: 10 - 2 and 12 - 0
    assert ci.decision == ">"
    assert difference_interval([0.0, 1.0, 2.0], [10.0, 11.0, 12.0]).decision == "<"
    same = difference_interval([0.0, 2.0], [1.0, 1.0])  # differences -1, 0 or 1
    assert (same.low, same.high, same.decision) == (-1.0, 1.0, "undecided")


def test_seeded_and_repeatable():
    values = np.random.default_rng(1).normal(size=5)
    assert bootstrap_interval(values, seed=3) == bootstrap_interval(values, seed=3)
    assert bootstrap_interval(values, seed=3) != bootstrap_interval(values, seed=4)


def test_coverage_of_the_mean_is_near_the_level():
    # 400 samples of 20 normal values: the 95 % interval should hold the true mean about 95 % of the
    # time (the percentile bootstrap runs a little under at n = 20); tolerance 0.88-0.99
    rng = np.random.default_rng(0)
    hits = 0
    for _ in range(400):
        ci = bootstrap_interval(
            rng.normal(5.0, 2.0, size=20), n_resamples=2_000, seed=int(rng.integers(1 << 30))
        )
        hits += ci.low <= 5.0 <= ci.high
    assert 0.88 <= hits / 400 <= 0.99


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"values": [1.0]}, "values needs at least 2 values"),
        ({"values": [1.0, float("nan")]}, "values must be finite"),
        ({"values": [1.0, 2.0], "level": 1.5}, r"level must be in \(0, 1\)"),
        ({"values": [1.0, 2.0], "n_resamples": 10}, "n_resamples must be an integer >= 100"),
    ],
)
def test_bad_input_names_the_parameter(kwargs, match):
    with pytest.raises(ValueError, match=match):
        bootstrap_interval(**kwargs)
    with pytest.raises(ValueError, match="b needs at least 2"):
        difference_interval([1.0, 2.0], [1.0])


def test_interval_decision_at_the_edges():
    assert Interval(1.0, 0.0, 2.0, 0.95).decision == "undecided"  # 0 on the edge is not excluded
    assert Interval(1.0, 0.1, 2.0, 0.95).decision == ">"
