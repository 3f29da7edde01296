"""Seeds of the nodes' sampling that depend only on (seed, node, epoch), not on the order of draws.

FedPG's default (``node_seeding="sequential"``) draws every batch's seeds from one generator in
a fixed order: node 0, node 1, ..., then the master. That is exact in one process, but a real
federation (Flower clients on separate machines, replies arriving in any order, a node that
drops out for a round) cannot share one generator. With ``node_seeding="per_node"`` node n's
batch of epoch c is seeded by :func:`node_sample_seeds` ``(seed, n, c)`` alone, so an
in-process FedPG and a Flower client that knows its partition id and the round draw the very
same traces; B, M and the master's batches stay on the model's generator (the server's).
"""

from __future__ import annotations

import numpy as np

#: ``FedPG(node_seeding=...)`` values.
NODE_SEEDINGS = ("sequential", "per_node")
#: Separates this stream from other uses of ``SeedSequence([seed, ...])``.
_NODE_STREAM = 0x5EED_0DE5
_MAX_SEED = 2**31 - 1


def _check_non_negative(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
        raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
    return int(value)


def node_sample_seeds(seed: int, node: int, epoch: int) -> tuple[int, int]:
    """
    The (env reset seed, torch seed) of node ``node``'s batch in epoch ``epoch``.

    :param seed: The run's seed (>= 0).
    :param node: The node's index, Flower's partition id (>= 0).
    :param epoch: The epoch c, counted from 1 (Flower's round).
    :return: Two seeds in [0, 2^31 - 1).
    """
    entropy = [
        _NODE_STREAM,
        _check_non_negative("seed", seed),
        _check_non_negative("node", node),
        _check_non_negative("epoch", epoch),
    ]
    state = np.random.SeedSequence(entropy).generate_state(2, dtype=np.uint64)
    return int(state[0] % _MAX_SEED), int(state[1] % _MAX_SEED)
