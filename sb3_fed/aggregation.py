"""Aggregation of the local gradients into the master's reference gradient (paper Alg. 1 line 13).

mu^(c) = 1/N sum_n mu_n^(c) (Sec. IV.C, after Eq. (globalG)). The rule is a strategy object:
subclass :class:`AggregationStrategy` and pass an instance as ``FedPG(aggregation=...)`` to try
another one (a trimmed mean or a geometric median for Byzantine robustness, a weighted mean...).
"""

from __future__ import annotations

import torch as th


class AggregationStrategy:
    """
    Base class: turns the N local gradient vectors into one (the mu of Eq. (globalG)).

    Override :meth:`__call__`. The strategy is pickled with the model on ``save()``.
    """

    name = "custom"

    def __call__(self, gradients: th.Tensor) -> th.Tensor:
        """
        :param gradients: mu_n, shape (N, D).
        :return: The aggregated gradient, shape (D,).
        """
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class MeanAggregation(AggregationStrategy):
    """The paper's rule: mu = 1/N sum_n mu_n."""

    name = "mean"

    def __call__(self, gradients: th.Tensor) -> th.Tensor:
        return gradients.mean(dim=0)


AGGREGATIONS = ("mean",)


def make_aggregation(aggregation: str | AggregationStrategy) -> AggregationStrategy:
    """
    :param aggregation: ``"mean"`` or an :class:`AggregationStrategy` instance (used as is).
    :return: The strategy.
    """
    if isinstance(aggregation, AggregationStrategy):
        return aggregation
    if aggregation == "mean":
        return MeanAggregation()
    raise ValueError(
        f"aggregation must be one of {AGGREGATIONS} or an AggregationStrategy, got {aggregation!r}"
    )
