"""The aggregation strategy interface and the paper's mean (Alg. 1 line 13).

Kept apart from :mod:`sb3_fed.aggregation` (the registry) so the robust rules of
:mod:`sb3_fed.robust_aggregation` and :mod:`sb3_fed.fedpg_br_filter` can subclass it without an
import cycle. Import everything from :mod:`sb3_fed.aggregation`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch as th


class AggregationStrategy:
    """
    Base class: turns the N local gradient vectors into one (the mu of Eq. (globalG)).

    Override :meth:`__call__`. The strategy is pickled with the model on ``save()``. FedPG calls,
    in this order:

    - :meth:`setup` once, with the number of nodes, when the model is built (a rule that cannot
      run with that many nodes, e.g. Krum with n < 2f + 3, raises there);
    - every epoch, :meth:`update_context` with the epoch's batch size B^(c), :meth:`update_senders`
      with the nodes of the rows, then :meth:`__call__` with the gradients of the nodes that sent
      one (fewer than N rows when some sent nothing).

    A rule that keeps some nodes and drops others records which in :attr:`selected`, a boolean
    array with one entry per row of the last call (None if the rule uses every row), for logging.
    :meth:`max_faulty` declares how many Byzantine nodes the rule tolerates; :func:`sb3_fed.faults.make_faults`
    refuses more.
    """

    name = "custom"

    def __init__(self) -> None:
        self.selected: np.ndarray | None = None

    def setup(self, n_nodes: int) -> None:
        """
        Check the rule can aggregate ``n_nodes`` gradients (called once by FedPG; default: no check).

        :param n_nodes: N.
        """

    def update_context(self, n_traces: int) -> None:
        """
        Per-epoch context (called by FedPG before :meth:`__call__`; default: ignored).

        :param n_traces: B^(c), the traces each node sampled this epoch.
        """

    def update_senders(self, nodes: Sequence[int]) -> None:
        """
        The node that sent each row of the next :meth:`__call__` (called by FedPG; default: ignored),
        for rules that keep a record per node.

        :param nodes: One node per row, ascending.
        """

    def max_faulty(self, n_nodes: int) -> int | None:
        """
        The largest number of Byzantine nodes among ``n_nodes`` the rule is designed to tolerate.

        :param n_nodes: N.
        :return: That number, or None if the rule claims no tolerance and must not refuse faults
            (the mean, kept as the baseline that attacks break).
        """
        return None

    def __call__(self, gradients: th.Tensor) -> th.Tensor:
        """
        :param gradients: mu_n, shape (N, D).
        :return: The aggregated gradient, shape (D,).
        """
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class MeanAggregation(AggregationStrategy):
    """The paper's rule: mu = 1/N sum_n mu_n. One Byzantine node moves it arbitrarily far."""

    name = "mean"

    def __call__(self, gradients: th.Tensor) -> th.Tensor:
        self.selected = None
        return gradients.mean(dim=0)


def check_gradients(gradients: th.Tensor, rule: str) -> None:
    """
    Raise a clear error unless ``gradients`` is a non-empty (N, D) tensor.

    :param gradients: The stacked gradients.
    :param rule: The rule's name, for the message.
    """
    if not isinstance(gradients, th.Tensor) or gradients.dim() != 2 or gradients.shape[0] < 1:
        shape = tuple(gradients.shape) if isinstance(gradients, th.Tensor) else type(gradients).__name__
        raise ValueError(f"{rule}: gradients must be a tensor of shape (N, D) with N >= 1, got {shape}")


def check_int(value: object, name: str, low: int, high: int | None = None) -> int:
    """
    :param value: The value to check.
    :param name: The parameter's name, for the message.
    :param low: Smallest allowed value.
    :param high: Largest allowed value (None: unbounded).
    :return: ``value`` as an int.
    """
    upper = "inf" if high is None else str(high)
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(f"{name} must be an integer in [{low}, {upper}], got {value!r}")
    if value < low or (high is not None and value > high):
        raise ValueError(f"{name} must be an integer in [{low}, {upper}], got {value!r}")
    return int(value)


def check_positive(value: object, name: str) -> float:
    """
    :param value: The value to check.
    :param name: The parameter's name, for the message.
    :return: ``value`` as a float > 0.
    """
    if isinstance(value, bool) or not isinstance(value, int | float | np.number) or not np.isfinite(value):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    if value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def exact_distances(gradients: th.Tensor) -> th.Tensor:
    """
    Euclidean distances ||mu_n - mu_n'||_2, computed exactly in float64 (no |a|^2 + |b|^2 - 2ab
    expansion, which loses the small honest distances next to large gradients).

    :param gradients: Shape (N, D).
    :return: Shape (N, N), float64, zero diagonal.
    """
    grads = gradients.detach().double()
    return th.cdist(grads.unsqueeze(0), grads.unsqueeze(0), compute_mode="donot_use_mm_for_euclid_dist")[0]
