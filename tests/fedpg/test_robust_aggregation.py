"""Robust aggregation rules (sb3_fed.robust_aggregation, sb3_fed.fedpg_br_filter): hand-computed values,
planted outliers, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from sb3_fed.aggregation import (
    AGGREGATIONS,
    AggregationStrategy,
    CenteredClipping,
    CoordinateMedian,
    FedPGBRFilter,
    GeometricMedian,
    Krum,
    MeanAggregation,
    MultiKrum,
    TrimmedMean,
    make_aggregation,
)
from sb3_fed.fedpg_br_filter import filter_round

# Five 2-D gradients: four honest ones around (1, 1) and node 4 far away.
POINTS = th.tensor([[0.0, 1.0], [1.0, 0.0], [2.0, 1.0], [1.0, 2.0], [100.0, -50.0]], dtype=th.float64)
# Six: the same with the honest centre (1, 1) first, for the filter (its MOM is then node 0).
FILTER_POINTS = th.cat([th.tensor([[1.0, 1.0]], dtype=th.float64), POINTS])
HONEST = [True, True, True, True, True, False]
V6 = 2 * np.log(2 * 6 / 0.6)  # FedPG-BR's V = 2 log(2N / delta) for N = 6


def test_mean_is_unchanged():
    assert th.equal(MeanAggregation()(POINTS), POINTS.mean(dim=0))
    assert make_aggregation("mean").max_faulty(10) is None


def test_coordinate_median_hand_computed():
    # x: 0, 1, 1, 2, 100 -> 1; y: -50, 0, 1, 1, 2 -> 1
    assert th.allclose(CoordinateMedian()(POINTS), th.tensor([1.0, 1.0], dtype=th.float64))
    # even N: mean of the two middle values (torch.median would give the lower one)
    even = th.tensor([[1.0], [2.0], [4.0], [10.0]])
    assert th.allclose(CoordinateMedian()(even), th.tensor([3.0]))
    assert CoordinateMedian().max_faulty(10) == 4


def test_trimmed_mean_hand_computed():
    # k = 1: x drops 0 and 100 -> mean(1, 1, 2) = 4/3; y drops -50 and 2 -> mean(0, 1, 1) = 2/3
    out = TrimmedMean(trim=1)(POINTS)
    assert th.allclose(out, th.tensor([4.0 / 3.0, 2.0 / 3.0], dtype=th.float64), atol=1e-12)
    # a fraction: floor(0.3 * 5) = 1, the same
    assert th.allclose(TrimmedMean(trim=0.3)(POINTS), out)
    # k = 0 is the mean
    assert th.allclose(TrimmedMean(trim=0)(POINTS), POINTS.mean(dim=0))
    assert TrimmedMean(trim=3).max_faulty(10) == 3
    assert TrimmedMean().max_faulty(10) == 3  # default 0.3 N per side


def test_geometric_median_hand_computed():
    # collinear 1-D points: the geometric median is the ordinary median
    line = th.tensor([[0.0], [1.0], [10.0]])
    assert th.allclose(GeometricMedian()(line), th.tensor([1.0]), atol=1e-5)
    # a square's corners, twice its centre and an outlier: at the centre the corners' unit vectors
    # cancel and the outlier's (norm 1) is less than the centre's weight 2, so the centre is the
    # minimiser wherever the outlier is
    square = th.tensor([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0], [2.0, 2.0], [1.0, 1.0], [1.0, 1.0], [1e6, 1e6]])
    rule = GeometricMedian(tol=1e-10)
    out = rule(square)
    assert th.allclose(out, th.tensor([1.0, 1.0]), atol=1e-5)
    assert rule.n_iterations >= 1


def test_geometric_median_of_three_points_is_the_fermat_point():
    # equilateral triangle: the Fermat point is the centroid
    triangle = th.tensor([[0.0, 0.0], [2.0, 0.0], [1.0, np.sqrt(3.0)]], dtype=th.float64)
    out = GeometricMedian(tol=1e-12, max_iter=1000)(triangle)
    assert th.allclose(out, triangle.mean(dim=0), atol=1e-6)


def test_krum_hand_computed():
    # N = 5, f = 1: each score sums the N - f - 2 = 2 smallest squared distances to the others.
    # node 0: to 1: 2, to 2: 4, to 3: 2 -> 2 + 2 = 4; nodes 1, 2, 3 likewise 4; node 4 far.
    rule = MultiKrum(n_byzantine=1)
    scores = rule.scores(POINTS)
    assert th.allclose(scores[:4], th.full((4,), 4.0, dtype=th.float64))
    assert scores[4] > 1e3
    # m = N - f = 4: the mean of the four honest points
    assert th.allclose(rule(POINTS), th.tensor([1.0, 1.0], dtype=th.float64))
    np.testing.assert_array_equal(rule.selected, [True, True, True, True, False])
    # Krum: one gradient; ties go to the lowest index
    krum = Krum(n_byzantine=1)
    assert th.equal(krum(POINTS), POINTS[0])
    np.testing.assert_array_equal(krum.selected, [True, False, False, False, False])


def test_filter_round_hand_computed():
    distances = th.cdist(FILTER_POINTS, FILTER_POINTS)
    # T = 1.5: the centre sees itself and 4 corners at 1, each corner itself, the centre and two
    # corners at sqrt(2): all > N / 2 = 3; the MOM is the centre, within 1.5 of every honest node
    kept = filter_round(FILTER_POINTS, distances, threshold=1.5)
    np.testing.assert_array_equal(kept.numpy(), HONEST)
    # T = 0.9: every node sees only itself, S is empty
    assert not filter_round(FILTER_POINTS, distances, threshold=0.9).any()


def test_fedpg_br_thresholds_follow_the_paper():
    rule = FedPGBRFilter(sigma=0.5, delta=0.6, batch_size=16)
    t1, t2 = rule.thresholds(th.zeros(6, 6))
    assert t1 == pytest.approx(2 * 0.5 * np.sqrt(V6 / 16), rel=1e-12)
    assert t2 == pytest.approx(1.0, rel=1e-12)
    assert rule.max_faulty(10) == 4  # floor(0.4 N)


def test_fedpg_br_r1_keeps_the_honest_points():
    # sigma with T1 = 2 sigma sqrt(V / B) = 1.5 -> R1 keeps the 5 honest points (5 >= 0.6 N = 3.6)
    rule = FedPGBRFilter(sigma=1.5 / (2 * np.sqrt(V6 / 16)), batch_size=16)
    out = rule(FILTER_POINTS)
    assert rule.last_rule == "R1"
    assert rule.last_thresholds[0] == pytest.approx(1.5)
    np.testing.assert_array_equal(rule.selected, HONEST)
    assert th.allclose(out, th.tensor([1.0, 1.0], dtype=th.float64))


def test_fedpg_br_falls_back_to_r2_then_to_the_median():
    # B with sqrt(V / B) <= 1/3 and sigma = 0.75: T1 <= 0.5 keeps nobody, R2's T2 = 2 sigma = 1.5
    rule = FedPGBRFilter(sigma=0.75, batch_size=int(np.ceil(9 * V6)))
    out = rule(FILTER_POINTS)
    assert rule.last_thresholds[0] <= 0.5 and rule.last_thresholds[1] == pytest.approx(1.5)
    assert rule.last_rule == "R2"
    np.testing.assert_array_equal(rule.selected, HONEST)
    assert th.allclose(out, th.tensor([1.0, 1.0], dtype=th.float64))
    # sigma far too small: nobody passes either round, the coordinate-wise median is used
    tiny = FedPGBRFilter(sigma=1e-3, batch_size=16)
    assert th.allclose(tiny(FILTER_POINTS), CoordinateMedian()(FILTER_POINTS))
    assert tiny.last_rule == "none" and tiny.n_fallbacks == 1 and not tiny.selected.any()


def test_fedpg_br_removes_planted_outliers_and_keeps_honest_gradients():
    # 10 nodes, D = 500: 7 honest gradients g + noise (B = 16 traces of per-trace std 1 per
    # coordinate: honest distances about 8), 3 planted sign-flipped ones (about 80 away); both the
    # paper's sigma (T1 = 30) and "auto" (T1 = 1.5 x 8) separate them.
    generator = th.Generator().manual_seed(0)
    n_dims, batch = 500, 16
    true_gradient = th.randn(n_dims, generator=generator)
    honest = true_gradient + th.randn(7, n_dims, generator=generator) / np.sqrt(batch)
    byzantine = -2.5 * (true_gradient + th.randn(3, n_dims, generator=generator) / np.sqrt(batch))
    gradients = th.cat([byzantine, honest])
    # the per-trace deviation ||g(tau) - grad J|| is about sqrt(D) = 22.4
    for rule in (
        FedPGBRFilter(sigma=float(np.sqrt(n_dims)), batch_size=batch),
        FedPGBRFilter(batch_size=batch),
    ):
        out = rule(gradients)
        np.testing.assert_array_equal(rule.selected, [False] * 3 + [True] * 7)
        assert th.allclose(out, honest.mean(dim=0), atol=1e-6)
        # the mean is pulled far from the true gradient, the filter is not
        assert (out - true_gradient).norm() < 0.2 * (gradients.mean(dim=0) - true_gradient).norm()


def test_fedpg_br_keeps_every_honest_gradient_without_attackers():
    generator = th.Generator().manual_seed(1)
    gradients = th.randn(10, 300, generator=generator) / 4.0 + 1.0
    rule = FedPGBRFilter(batch_size=16)
    out = rule(gradients)
    assert rule.selected.all()
    assert th.allclose(out, gradients.mean(dim=0))


def test_centered_clipping_hand_computed():
    points = th.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [10.0, 10.0]], dtype=th.float64)
    # v0 = coordinate median (0.5, 0.5); offsets (-.5, -.5), (.5, -.5), (-.5, .5) kept (norm 0.707 <= 1),
    # (9.5, 9.5) clipped to length 1: (0.7071, 0.7071); v1 = v0 + their mean
    rule = CenteredClipping(tau=1.0, n_iter=1)
    shift = (-0.5 + 1.0 / np.sqrt(2.0)) / 4.0
    np.testing.assert_allclose(rule(points).numpy(), [0.5 + shift, 0.5 + shift], rtol=0, atol=1e-12)
    assert rule.clipped.tolist() == [False, False, False, True] and rule.last_tau == 1.0
    # auto: tau = median of the distances from v0, (0.707, 0.707, 0.707, 13.4) -> 0.707; nothing honest clipped
    auto = CenteredClipping(n_iter=1)
    auto(points)
    assert auto.last_tau == pytest.approx(np.sqrt(0.5), rel=1e-12)
    assert auto.clipped.tolist() == [False, False, False, True]
    # an infinite radius clips nothing: one iteration is the mean
    assert th.allclose(CenteredClipping(tau=float("inf"), n_iter=1)(POINTS), POINTS.mean(dim=0))
    assert CenteredClipping().max_faulty(5) == 2 and CenteredClipping().max_faulty(10) == 4


def test_centered_clipping_bounds_a_node_pull_whatever_it_sends():
    generator = th.Generator().manual_seed(4)
    honest = th.ones(4, 30, dtype=th.float64) + 0.3 * th.randn(4, 30, generator=generator, dtype=th.float64)
    rule = CenteredClipping(tau=0.5, n_iter=3)
    results = [rule(th.cat([th.full((1, 30), far, dtype=th.float64), honest])) for far in (-1e2, -1e4, -1e6)]
    # each iteration moves v by at most tau / N for the outlier, whatever its distance: the result
    # does not grow with it (the three differ only through the outlier's direction, by < 1e-3)
    assert max(float((r - results[0]).norm()) for r in results) < 1e-3
    # and it stays near the honest mean, closer than the honest gradients are to each other (about 2.3)
    spread = float(th.cdist(honest, honest).sum() / (4 * 3))
    assert float((results[-1] - honest.mean(dim=0)).norm()) < 0.5 * spread
    assert (
        float(
            (MeanAggregation()(th.cat([th.full((1, 30), -1e6, dtype=th.float64), honest])) - 1.0).abs().min()
        )
        > 1e4
    )


@pytest.mark.parametrize(
    "name",
    ["median", "trimmed_mean", "geometric_median", "multi_krum", "fedpg_br", "centered_clip"],
)
def test_every_robust_rule_resists_planted_outliers(name):
    generator = th.Generator().manual_seed(2)
    honest = th.ones(7, 50) + 0.1 * th.randn(7, 50, generator=generator)
    gradients = th.cat([th.full((3, 50), 1e4), honest])
    rule = make_aggregation(name)
    rule.setup(10)
    rule.update_context(16)
    out = rule(gradients)
    # the outliers are 1e4 away; every robust rule stays within the honest spread
    assert (out - 1.0).abs().max() < 0.5, name


def test_make_aggregation_names_and_parameters():
    assert AGGREGATIONS == (
        "mean",
        "median",
        "trimmed_mean",
        "geometric_median",
        "krum",
        "multi_krum",
        "fedpg_br",
        "centered_clip",
        "bucketing",
        "history_krum",
        "sign_guard",
    )
    for name in AGGREGATIONS:
        rule = make_aggregation(name)
        assert isinstance(rule, AggregationStrategy) and rule.name == name
    assert make_aggregation("trimmed_mean", trim=1).trim == 1
    rule = TrimmedMean(trim=2)
    assert make_aggregation(rule) is rule


@pytest.mark.parametrize(
    "call,match",
    [
        (lambda: make_aggregation("medoid"), "aggregation must be one of"),
        (lambda: make_aggregation(3), "aggregation must be one of"),
        (lambda: make_aggregation("trimmed_mean", cut=1), "bad parameters"),
        (lambda: make_aggregation(TrimmedMean(), trim=1), "apply to a rule name"),
        (lambda: TrimmedMean(trim=-1), r"trim must be an integer in \[0, inf\]"),
        (lambda: TrimmedMean(trim=0.5), r"trim must be an int >= 0 or a float in \[0, 0.5\)"),
        (lambda: TrimmedMean(trim="1"), "trim"),
        (lambda: TrimmedMean(trim=5).setup(10), r"2 \* k < N, got k=5"),
        (lambda: GeometricMedian(max_iter=0), r"max_iter must be an integer in \[1, inf\]"),
        (lambda: GeometricMedian(tol=0.0), "tol must be a finite number > 0"),
        (lambda: Krum(n_byzantine=-1), "n_byzantine"),
        (
            lambda: Krum(n_byzantine=4).setup(10),
            r"n_nodes >= 2 \* n_byzantine \+ 3, got n_nodes=10, n_byzantine=4",
        ),
        (
            lambda: MultiKrum(n_byzantine=3, n_selected=8).setup(10),
            r"n_selected must be in \[1, N - f\] = \[1, 7\]",
        ),
        (lambda: CenteredClipping(tau=0.0), r"tau must be a number > 0 \(inf: the mean\) or 'auto', got 0.0"),
        (lambda: CenteredClipping(tau=float("nan")), "tau must be a number > 0"),
        (lambda: CenteredClipping(tau="median"), r"tau must be a number > 0 \(inf: the mean\) or 'auto'"),
        (lambda: CenteredClipping(n_iter=0), r"n_iter must be an integer in \[1, inf\]"),
        (lambda: CenteredClipping(tau_scale=-1.0), "tau_scale must be a finite number > 0"),
        (lambda: FedPGBRFilter(sigma=0.0), "sigma must be a finite number > 0"),
        (lambda: FedPGBRFilter(sigma="paper"), "sigma must be a finite number > 0"),
        (lambda: FedPGBRFilter(delta=1.0), r"delta must be in \(0, 1\)"),
        (lambda: FedPGBRFilter(alpha=0.5), r"alpha must be in \[0, 0.5\)"),
        (lambda: FedPGBRFilter(batch_size=0), "batch_size"),
        (lambda: FedPGBRFilter()(POINTS), "needs the batch size B"),
        (lambda: CoordinateMedian()(th.zeros(3)), r"gradients must be a tensor of shape \(N, D\)"),
    ],
)
def test_bad_input_raises_a_clear_error(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_rules_are_repeatable_and_keep_dtype():
    gradients = th.randn(6, 20, generator=th.Generator().manual_seed(3))
    for name in AGGREGATIONS:
        # two rules made alike give the same result (bucketing: the same seeded shuffle)
        rule, twin = make_aggregation(name), make_aggregation(name)
        rule.update_context(16)
        twin.update_context(16)
        first, second = rule(gradients), twin(gradients)
        assert first.shape == (20,) and first.dtype == th.float32
        assert th.equal(first, second), name
