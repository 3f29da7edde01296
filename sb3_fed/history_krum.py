"""History Krum: Multi-Krum that selects by each node's record, not by one epoch (replaces the mean of Alg. 1 line 13).

On heterogeneous nodes (our hotspots are different MDPs) one epoch's gradients do not give the
attacker away reliably: an honest node is the farthest now and then, and a rule that judges each
epoch alone keeps the attacker in some epochs and drops an honest node in them. A node that
attacks all the time is far in most epochs, though. This rule keeps, per node, an exponential mean
of its Krum score normalised by the epoch's median score (the normalisation makes epochs of large
and of small gradients count alike), and averages the gradients of the nodes with the lowest
means. It borrows the idea of Karimireddy et al.'s "learning from history" (ICML 2021,
https://arxiv.org/abs/2012.10333), applied to the selection instead of the messages. See
``docs/modules/byzantine.md``, "History Krum".

What it does not stop: an attacker that behaves honestly long enough to build a record, then
attacks, keeps its place for about 1 / (1 - beta) epochs.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch as th

from sb3_fed.aggregation_base import check_gradients
from sb3_fed.robust_aggregation import MultiKrum

#: the largest relative score one epoch adds to a node's record
RELATIVE_CAP = 1e6


class HistoryKrum(MultiKrum):
    """
    Multi-Krum on each node's record: with s_n^(c) node n's Krum score in epoch c (the sum of the
    squared distances to its N - f - 2 nearest other gradients, :meth:`MultiKrum.scores`),

    u_n^(c) = beta u_n^(c') + (1 - beta) s_n^(c) / median_n' s_n'^(c),   u_n = s_n / median s the first time,

    with c' the last epoch node n sent in, and mu = the mean of the m gradients of lowest u_n
    (ties: lower node index first). beta = 0 is :class:`MultiKrum`.

    FedPG tells the rule which node sent each row (:meth:`update_senders`); called directly, row n
    is node n. The records are saved with the model, so a loaded model continues them. It tolerates
    what Multi-Krum tolerates: N >= 2f + 3. :attr:`suspicion` holds the records (NaN for a node
    that never sent), :attr:`selected` the rows kept by the last call.

    :param n_byzantine: f; None: the most Krum allows, floor((N - 3) / 2).
    :param n_selected: m in [1, N - f]; None: N - f.
    :param beta: The weight of a node's past scores, in [0, 1).
    """

    name = "history_krum"

    def __init__(self, n_byzantine: int | None = None, n_selected: int | None = None, beta: float = 0.9):
        super().__init__(n_byzantine=n_byzantine, n_selected=n_selected)
        if isinstance(beta, bool) or not isinstance(beta, int | float | np.number) or not 0 <= beta < 1:
            raise ValueError(f"beta must be a number in [0, 1), got {beta!r}")
        self.beta = float(beta)
        self.suspicion: np.ndarray | None = None
        self._senders: list[int] | None = None

    def setup(self, n_nodes: int) -> None:
        super().setup(n_nodes)
        if self.suspicion is None or self.suspicion.shape[0] != n_nodes:
            self.suspicion = np.full(n_nodes, np.nan)

    def update_senders(self, nodes: Sequence[int]) -> None:
        self._senders = [int(node) for node in nodes]

    def _rows_nodes(self, n_rows: int) -> np.ndarray:
        senders = self._senders
        self._senders = None  # one call's senders: a later direct call is row n = node n again
        nodes = np.arange(n_rows) if senders is None else np.asarray(senders, dtype=np.int64)
        if nodes.shape[0] != n_rows:
            raise ValueError(f"{self.name}: {n_rows} gradients but {nodes.shape[0]} senders")
        if nodes.size and nodes.min() < 0:
            raise ValueError(f"{self.name}: senders must be nodes >= 0, got {nodes.tolist()}")
        size = int(nodes.max()) + 1 if nodes.size else 0
        if self.suspicion is None:
            self.suspicion = np.full(size, np.nan)
        elif size > self.suspicion.shape[0]:
            raise ValueError(
                f"{self.name}: senders must lie in [0, {self.suspicion.shape[0] - 1}], got {nodes.tolist()}"
            )
        return nodes

    def __call__(self, gradients: th.Tensor) -> th.Tensor:
        check_gradients(gradients, self.name)
        n_rows = gradients.shape[0]
        nodes = self._rows_nodes(n_rows)
        m = self._m(n_rows, self._f(n_rows))
        scores = self.scores(gradients).cpu().numpy()
        median = float(np.median(scores))
        # capped, so one epoch cannot make a record infinite (e.g. a median score of 0: most
        # gradients identical, and those that differ stand out)
        relative = (
            np.minimum(scores / median, RELATIVE_CAP)
            if median > 0
            else np.where(scores > 0, RELATIVE_CAP, 1.0)
        )
        past = self.suspicion[nodes]
        self.suspicion[nodes] = np.where(
            np.isnan(past), relative, self.beta * past + (1.0 - self.beta) * relative
        )
        chosen = np.argsort(self.suspicion[nodes], kind="stable")[:m]
        selected = np.zeros(n_rows, dtype=bool)
        selected[chosen] = True
        self.selected = selected
        return gradients[th.as_tensor(chosen, device=gradients.device)].mean(dim=0)

    def __repr__(self) -> str:
        return (
            f"HistoryKrum(n_byzantine={self.n_byzantine!r}, n_selected={self.n_selected!r}, beta={self.beta})"
        )
