"""Node momentum: each node sends the running mean of its gradients, not the epoch's alone.

Karimireddy, He and Jaggi (ICML 2021, "Learning from history for Byzantine robust optimization",
https://arxiv.org/abs/2012.10333): a robust rule cannot tell an attacker from an honest node whose
gradient is noisy, and an attacker hides inside the honest spread. If every honest node sends an
exponential mean of its gradients, the noise of what it sends shrinks by sqrt((1 - beta) / (1 +
beta)) (0.23 at beta = 0.9) while the attacker can still send what it likes; the rule then sees
honest messages that agree more, around which it clips or chooses. The momentum is the nodes'
(computed before a fault acts, so a Byzantine node sees and corrupts momenta), not the server's.
See ``docs/modules/byzantine.md``, "Node momentum".
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch as th


def check_beta(beta: object) -> float:
    """
    :param beta: The momentum's weight of the past.
    :return: ``beta`` as a float in [0, 1).
    """
    if isinstance(beta, bool) or not isinstance(beta, int | float | np.number) or not 0 <= beta < 1:
        raise ValueError(f"node_momentum must be a number in [0, 1), got {beta!r}")
    return float(beta)


class NodeMomentum:
    """
    What node n sends in epoch c: m_n^(c) = beta m_n^(c') + (1 - beta) mu_n^(c), with c' the last
    epoch it sent in, and m_n = mu_n the first time (no zero start, so the first steps are not
    shrunk by 1 - beta). mu_n is the node's local gradient (Alg. 1 line 11), the server then
    aggregates the m_n (line 13) and the personalisation rule (Alg. 2) measures their distances.

    One buffer per node, shape (N, D), kept with the model (pickled on ``save()``), so a loaded
    model continues the same momenta. beta = 0 sends the gradient itself.

    :param beta: The weight of the past, in [0, 1); the paper above uses 0.9.
    """

    name = "node_momentum"

    def __init__(self, beta: float = 0.9):
        self.beta = check_beta(beta)
        self.n_nodes: int | None = None
        self.buffers: th.Tensor | None = None
        self.started: np.ndarray | None = None

    def setup(self, n_nodes: int) -> None:
        """
        Size the buffers for ``n_nodes`` nodes (kept when already sized, e.g. on load).

        :param n_nodes: N.
        """
        if self.started is not None and self.started.shape[0] != n_nodes:
            raise ValueError(
                f"node_momentum holds {self.started.shape[0]} nodes' buffers, the federation has {n_nodes}"
            )
        self.n_nodes = int(n_nodes)
        if self.started is None:
            self.started = np.zeros(self.n_nodes, dtype=bool)

    def reset(self) -> None:
        """Forget every node's past (the next message of each node is its gradient)."""
        self.buffers = None
        if self.started is not None:
            self.started[:] = False

    def __call__(self, gradients: th.Tensor, nodes: Sequence[int]) -> th.Tensor:
        """
        :param gradients: mu_n of the nodes that computed one this epoch, shape (len(nodes), D).
        :param nodes: Those nodes, one per row.
        :return: Their momenta m_n, shape (len(nodes), D); the buffers are updated.
        """
        if self.started is None or self.n_nodes is None:
            raise RuntimeError("NodeMomentum.setup(n_nodes) must run before the first call")
        if not isinstance(gradients, th.Tensor) or gradients.dim() != 2 or gradients.shape[0] != len(nodes):
            shape = tuple(gradients.shape) if isinstance(gradients, th.Tensor) else type(gradients).__name__
            raise ValueError(f"node_momentum: gradients must have shape ({len(nodes)}, D), got {shape}")
        rows = np.asarray(nodes, dtype=np.int64)
        if rows.size and (rows.min() < 0 or rows.max() >= self.n_nodes):
            raise ValueError(f"node_momentum: nodes must lie in [0, {self.n_nodes - 1}], got {list(nodes)}")
        grads = gradients.detach()
        if self.buffers is None or self.buffers.shape[1] != grads.shape[1]:
            if self.buffers is not None and self.started.any():
                raise ValueError(
                    f"node_momentum: gradients of size {grads.shape[1]}, the buffers hold {self.buffers.shape[1]}"
                )
            self.buffers = th.zeros(self.n_nodes, grads.shape[1], dtype=grads.dtype, device=grads.device)
        index = th.as_tensor(rows, device=grads.device)
        started = th.as_tensor(self.started[rows], device=grads.device).unsqueeze(1)
        previous = self.buffers.index_select(0, index).to(grads.dtype)
        momenta = th.where(started, self.beta * previous + (1.0 - self.beta) * grads, grads)
        self.buffers[index] = momenta.to(self.buffers.dtype)
        self.started[rows] = True
        return momenta

    def __repr__(self) -> str:
        return f"NodeMomentum(beta={self.beta})"


def make_node_momentum(node_momentum: float | NodeMomentum | None) -> NodeMomentum | None:
    """
    :param node_momentum: None or 0 (off: nodes send their gradients), beta in (0, 1), or a
        :class:`NodeMomentum`.
    :return: The strategy, or None when off.
    """
    if node_momentum is None or isinstance(node_momentum, NodeMomentum):
        return node_momentum
    beta = check_beta(node_momentum)
    return NodeMomentum(beta) if beta > 0 else None
