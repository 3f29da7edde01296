"""Bucketing: a robust rule made for heterogeneous nodes (replaces the mean of Alg. 1 line 13).

Karimireddy, He and Jaggi (ICLR 2022, "Byzantine-robust learning on heterogeneous datasets via
bucketing", https://arxiv.org/abs/2006.09365): robust rules that choose or clip nodes mistake
honest nodes that differ (our hotspots are different MDPs) for attackers, and an attacker hides
inside the honest spread. Averaging random buckets of s nodes first shrinks that spread by about
sqrt(s) while a Byzantine node still spoils only its own bucket, so the inner rule then sees
bucket means that agree more. See ``docs/modules/byzantine.md``.
"""

from __future__ import annotations

import math

import numpy as np
import torch as th

from sb3_fed.aggregation_base import AggregationStrategy, check_gradients, check_int
from sb3_fed.robust_aggregation import CenteredClipping


class Bucketing(AggregationStrategy):
    """
    Bucketing around a robust rule: every call shuffles the N gradients, averages them in
    ceil(N / s) buckets of s (the last one smaller when s does not divide N), and returns the inner
    rule applied to the bucket means.

    f Byzantine nodes spoil at most f buckets, so the rule tolerates as many nodes as the inner
    rule tolerates buckets of ceil(N / s) (e.g. 1 of 5 nodes with s = 2 and centered clipping: 1
    of 3 buckets). s = 1 is the inner rule on the shuffled gradients. The shuffle comes from a
    seeded NumPy generator, pickled with the model, so a loaded model continues the same buckets.

    :param rule: The inner rule (an :class:`AggregationStrategy`; by name through
        :func:`sb3_fed.aggregation.make_aggregation`); default: centered clipping with its
        automatic radius, as in the paper's experiments.
    :param bucket_size: s, the nodes averaged per bucket (>= 1; the paper uses 2).
    :param seed: Seed of the shuffle.
    """

    name = "bucketing"

    def __init__(self, rule: AggregationStrategy | None = None, bucket_size: int = 2, seed: int = 0):
        super().__init__()
        rule = CenteredClipping() if rule is None else rule
        if not isinstance(rule, AggregationStrategy) or isinstance(rule, Bucketing):
            raise ValueError(f"rule must be an AggregationStrategy other than Bucketing, got {rule!r}")
        self.rule = rule
        self.bucket_size = check_int(bucket_size, "bucket_size", 1)
        self.seed = check_int(seed, "seed", 0)
        self.rng = np.random.default_rng(self.seed)
        self.last_buckets: list[np.ndarray] = []

    def n_buckets(self, n_nodes: int) -> int:
        """:return: ceil(N / s), the inner rule's number of inputs."""
        return math.ceil(n_nodes / self.bucket_size)

    def setup(self, n_nodes: int) -> None:
        self.rule.setup(self.n_buckets(n_nodes))

    def max_faulty(self, n_nodes: int) -> int | None:
        return self.rule.max_faulty(self.n_buckets(n_nodes))

    def update_context(self, n_traces: int) -> None:
        self.rule.update_context(n_traces)

    def __call__(self, gradients: th.Tensor) -> th.Tensor:
        check_gradients(gradients, self.name)
        n_nodes = gradients.shape[0]
        order = self.rng.permutation(n_nodes)
        self.last_buckets = [order[i : i + self.bucket_size] for i in range(0, n_nodes, self.bucket_size)]
        index = th.as_tensor(order, device=gradients.device)
        shuffled = gradients.index_select(0, index)
        full = (n_nodes // self.bucket_size) * self.bucket_size
        means = [shuffled[:full].reshape(-1, self.bucket_size, gradients.shape[1]).mean(dim=1)]
        if full < n_nodes:
            means.append(shuffled[full:].mean(dim=0, keepdim=True))
        result = self.rule(th.cat(means))
        # a node counts as kept when the inner rule kept its bucket
        self.selected = None
        if self.rule.selected is not None:
            selected = np.zeros(n_nodes, dtype=bool)
            selected[order] = np.asarray(self.rule.selected, dtype=bool)[
                np.arange(n_nodes) // self.bucket_size
            ]
            self.selected = selected
        return result

    def __repr__(self) -> str:
        return f"Bucketing(rule={self.rule!r}, bucket_size={self.bucket_size}, seed={self.seed})"
