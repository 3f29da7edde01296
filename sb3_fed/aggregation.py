"""Aggregation of the local gradients into the master's reference gradient (paper Alg. 1 line 13).

mu^(c) = 1/N sum_n mu_n^(c) (Sec. IV.C, after Eq. (globalG)). The rule is a strategy object:
pass a name or an :class:`AggregationStrategy` instance as ``FedPG(aggregation=...)``.

=====================  ===========================================  ==============================
name                   class                                        tolerates f Byzantine of N
=====================  ===========================================  ==============================
``"mean"``             :class:`MeanAggregation` (the paper's)       none
``"median"``           :class:`CoordinateMedian`                    f < N / 2
``"trimmed_mean"``     :class:`TrimmedMean` (trim 0.3 N per side)   f <= k
``"geometric_median"`` :class:`GeometricMedian` (Weiszfeld)         f < N / 2
``"krum"``             :class:`Krum`                                N >= 2f + 3
``"multi_krum"``       :class:`MultiKrum`                           N >= 2f + 3
``"fedpg_br"``         :class:`FedPGBRFilter` (FedPG-BR, Alg. 1)    f <= alpha N, alpha < 1/2
``"centered_clip"``    :class:`CenteredClipping` (auto radius)      f < N / 2
``"bucketing"``        :class:`Bucketing` (buckets of 2, centered   what the inner rule tolerates
                       clipping inside)                             of ceil(N / 2) buckets
``"history_krum"``     :class:`HistoryKrum` (Multi-Krum on each      N >= 2f + 3
                       node's record of scores, beta 0.9)
``"sign_guard"``       :class:`SignGuard` (norm and sign filters,   f < N / 2
                       then a clipped mean)
=====================  ===========================================  ==============================

A name gives the rule with its default parameters; pass an instance for others
(``TrimmedMean(trim=1)``, ``Krum(n_byzantine=3)``, ``FedPGBRFilter(sigma=20.0)``); for
``"bucketing"`` the inner ``rule`` may be a name too (``make_aggregation("bucketing",
rule="median")``). Subclass
:class:`AggregationStrategy` for your own rule. See ``docs/modules/byzantine.md``.
"""

from __future__ import annotations

from typing import Any

from sb3_fed.aggregation_base import AggregationStrategy, MeanAggregation
from sb3_fed.bucketing import Bucketing
from sb3_fed.fedpg_br_filter import FedPGBRFilter
from sb3_fed.history_krum import HistoryKrum
from sb3_fed.robust_aggregation import (
    CenteredClipping,
    CoordinateMedian,
    GeometricMedian,
    Krum,
    MultiKrum,
    TrimmedMean,
)
from sb3_fed.sign_guard import SignGuard

__all__ = [
    "AGGREGATIONS",
    "AggregationStrategy",
    "Bucketing",
    "CenteredClipping",
    "CoordinateMedian",
    "FedPGBRFilter",
    "GeometricMedian",
    "HistoryKrum",
    "Krum",
    "MeanAggregation",
    "MultiKrum",
    "SignGuard",
    "TrimmedMean",
    "make_aggregation",
]

_REGISTRY: dict[str, type[AggregationStrategy]] = {
    "mean": MeanAggregation,
    "median": CoordinateMedian,
    "trimmed_mean": TrimmedMean,
    "geometric_median": GeometricMedian,
    "krum": Krum,
    "multi_krum": MultiKrum,
    "fedpg_br": FedPGBRFilter,
    "centered_clip": CenteredClipping,
    "bucketing": Bucketing,
    "history_krum": HistoryKrum,
    "sign_guard": SignGuard,
}

AGGREGATIONS = tuple(_REGISTRY)


def make_aggregation(aggregation: str | AggregationStrategy, **kwargs: Any) -> AggregationStrategy:
    """
    :param aggregation: One of :data:`AGGREGATIONS` or an :class:`AggregationStrategy` instance (used as is).
    :param kwargs: With a name: the rule's constructor arguments (e.g. ``trim=1`` for
        ``"trimmed_mean"``; a run config can choose a rule and its parameters this way).
    :return: The strategy.
    """
    if isinstance(aggregation, AggregationStrategy):
        if kwargs:
            raise ValueError(f"aggregation parameters {sorted(kwargs)} apply to a rule name, not an instance")
        return aggregation
    if not isinstance(aggregation, str) or aggregation not in _REGISTRY:
        raise ValueError(
            f"aggregation must be one of {AGGREGATIONS} or an AggregationStrategy, got {aggregation!r}"
        )
    if aggregation == "bucketing" and isinstance(kwargs.get("rule"), str):
        kwargs = {**kwargs, "rule": make_aggregation(kwargs["rule"])}  # the inner rule by name
    try:
        return _REGISTRY[aggregation](**kwargs)
    except TypeError as error:  # an argument the rule does not take
        raise ValueError(f"bad parameters {kwargs} for aggregation {aggregation!r}: {error}") from error
