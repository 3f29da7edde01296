"""Bucketing (sb3_fed.bucketing): hand-computed values, what it tolerates, the shuffle's seed, bad input."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch as th

from sb3_fed.aggregation import (
    Bucketing,
    CenteredClipping,
    CoordinateMedian,
    MeanAggregation,
    MultiKrum,
    make_aggregation,
)

# four honest 2-D gradients around (1, 1) and node 4 far away
POINTS = th.tensor([[0.0, 1.0], [1.0, 0.0], [2.0, 1.0], [1.0, 2.0], [100.0, -50.0]], dtype=th.float64)


def test_bucket_means_then_the_inner_rule_hand_computed():
    rule = Bucketing(CoordinateMedian(), bucket_size=2, seed=0)
    out = rule(POINTS)
    # seed 0 shuffles five nodes as 2, 4, 3, 0, 1
    np.testing.assert_array_equal(np.random.default_rng(0).permutation(5), [2, 4, 3, 0, 1])
    assert [b.tolist() for b in rule.last_buckets] == [[2, 4], [3, 0], [1]]
    # bucket means (51, -24.5), (0.5, 1.5), (1, 0): their coordinate-wise median is (1, 0)
    th.testing.assert_close(out, th.tensor([1.0, 0.0], dtype=th.float64))
    again = Bucketing(MeanAggregation(), bucket_size=2, seed=0)(POINTS)
    th.testing.assert_close(again, th.tensor([52.5 / 3, -23.0 / 3], dtype=th.float64))


def test_buckets_of_one_are_the_inner_rule():
    # the median does not depend on the order, so s = 1 gives the plain median (1, 1)
    th.testing.assert_close(Bucketing(CoordinateMedian(), bucket_size=1)(POINTS), CoordinateMedian()(POINTS))


def test_it_tolerates_what_the_inner_rule_tolerates_of_the_buckets():
    assert Bucketing().max_faulty(5) == 1  # centered clipping, 1 of 3 buckets
    assert Bucketing(bucket_size=2).max_faulty(10) == 2  # 2 of 5 buckets
    assert Bucketing(MultiKrum(), bucket_size=2).max_faulty(10) == 1  # Krum: 5 >= 2f + 3
    with pytest.raises(ValueError, match=r"n_nodes >= 2 \* n_byzantine \+ 3, got n_nodes=2"):
        Bucketing(MultiKrum(), bucket_size=3).setup(5)  # two buckets are too few for Krum


def test_a_planted_attacker_spoils_only_its_bucket():
    generator = th.Generator().manual_seed(2)
    honest = th.ones(4, 50) + 0.1 * th.randn(4, 50, generator=generator)
    gradients = th.cat([th.full((1, 50), -2.5e4), honest])
    out = Bucketing(seed=3)(gradients)
    # centered clipping around the bucket means' median: within the honest spread
    assert (out - 1.0).abs().max() < 0.5


def test_the_kept_nodes_follow_their_buckets():
    # ten nodes in five buckets; Multi-Krum keeps four of them and drops the attacker's
    generator = th.Generator().manual_seed(4)
    gradients = th.cat([th.full((1, 3), 1e3), th.ones(9, 3) + 0.1 * th.randn(9, 3, generator=generator)])
    rule = Bucketing(MultiKrum(n_byzantine=1), bucket_size=2, seed=0)
    rule(gradients)
    dropped = [bucket for bucket, keep in zip(rule.last_buckets, rule.rule.selected) if not keep]
    assert len(dropped) == 1 and 0 in dropped[0]
    expected = np.ones(10, dtype=bool)
    expected[dropped[0]] = False
    np.testing.assert_array_equal(rule.selected, expected)
    # an inner rule that keeps every row reports none
    clipped = Bucketing(CenteredClipping())
    clipped(POINTS)
    assert clipped.selected is None


def test_the_shuffle_is_seeded_and_survives_pickling():
    first, second = Bucketing(seed=5), Bucketing(seed=5)
    th.testing.assert_close(first(POINTS), second(POINTS))
    copy = pickle.loads(pickle.dumps(first))
    # the copy continues the same stream of buckets
    th.testing.assert_close(copy(POINTS), first(POINTS))
    assert [b.tolist() for b in copy.last_buckets] == [b.tolist() for b in first.last_buckets]


def test_make_aggregation_takes_the_inner_rule_by_name():
    rule = make_aggregation("bucketing", rule="median", bucket_size=3, seed=1)
    assert isinstance(rule.rule, CoordinateMedian) and (rule.bucket_size, rule.seed) == (3, 1)
    assert isinstance(make_aggregation("bucketing").rule, CenteredClipping)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: Bucketing(bucket_size=0), r"bucket_size must be an integer in \[1, inf\], got 0"),
        (lambda: Bucketing(seed=-1), r"seed must be an integer in \[0, inf\]"),
        (lambda: Bucketing(rule="median"), "rule must be an AggregationStrategy other than Bucketing"),
        (lambda: Bucketing(rule=Bucketing()), "rule must be an AggregationStrategy other than Bucketing"),
        (lambda: make_aggregation("bucketing", rule="medoid"), "aggregation must be one of"),
        (lambda: Bucketing()(th.zeros(3)), r"bucketing: gradients must be a tensor of shape \(N, D\)"),
    ],
)
def test_bad_input_raises_a_clear_error(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_fedpg_runs_it_by_name_with_a_faulty_node_and_saves_it(tmp_path):
    import sagin_envs
    from sb3_fed import FedPG

    small = dict(n_users=2, n_elements=4, phase_levels=3, horizon=3)
    model = FedPG(
        "HybridMlpPolicy",
        sagin_envs.make_federation(5, seed=0, **small),
        local_batch=4,
        master_batch=3,
        aggregation="bucketing",
        faults={0: "sign_flip"},
        policy_kwargs=dict(net_arch=[16, 8]),
        seed=0,
    )
    model.learn(total_traces=40)
    assert isinstance(model.aggregation_strategy, Bucketing) and model.aggregation_strategy.last_buckets
    assert all(th.isfinite(p).all() for p in model.policy.parameters())
    model.save(tmp_path / "model.zip")
    loaded = FedPG.load(tmp_path / "model.zip", env=sagin_envs.make_federation(5, seed=0, **small))
    assert (
        loaded.aggregation_strategy.rng.bit_generator.state
        == model.aggregation_strategy.rng.bit_generator.state
    )
    with pytest.raises(
        ValueError, match=r"2 Byzantine nodes of 5 sending: aggregation Bucketing.* tolerates at most 1"
    ):
        FedPG(
            "HybridMlpPolicy",
            sagin_envs.make_federation(5, seed=0, **small),
            aggregation="bucketing",
            faults={0: "sign_flip", 1: "sign_flip"},
        )
