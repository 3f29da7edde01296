"""SignGuard: hand-computed filters and clipped mean, the fallback, bad input, FedPG with "a little is enough"."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from small_federation import reload_and_continue, small_model

from sb3_fed import FedCallback
from sb3_fed.aggregation import SignGuard, make_aggregation


def test_sign_statistics_hand_computed():
    signs = SignGuard.sign_statistics(th.tensor([[0.0, 1.0, -1.0, 0.0], [2.0, 1.0, 3.0, -1.0]]))
    np.testing.assert_allclose(signs.numpy(), [[0.25, 0.5, 0.25], [0.75, 0.0, 0.25]], atol=1e-15)


def test_filters_and_clipped_mean_hand_computed():
    honest = [[1, -1, 1, -1, 2, -2], [2, -2, 1, -1, 1, -1]]
    large = [2, -2, 4, -4, 2, -2]  # honest signs, norm 2 x the median: kept, scaled by 1/2
    shifted = [-1, -1, -1, -1, -1, 1]  # 1/6 positive: the sign filter drops it
    huge = [10, -10, 10, -10, 10, -10]  # honest signs, 7 x the median norm: the norm filter drops it
    gradients = th.tensor([*honest, large, shifted, huge], dtype=th.float64)
    rule = SignGuard()
    out = rule(gradients)
    # median norm sqrt(12); kept: rows 0, 1 and row 2 scaled to sqrt(12)
    expected = (np.array(honest[0]) + np.array(honest[1]) + np.array(large) / 2) / 3
    np.testing.assert_allclose(out.numpy(), expected, rtol=1e-12)
    assert rule.selected.tolist() == [True, True, True, False, False]
    np.testing.assert_allclose(rule.last_signs[3], [1 / 6, 0.0, 5 / 6], atol=1e-15)


def test_even_number_of_rows_uses_the_middle_mean():
    # norms 1, 2, 3, 10: median 2.5, so the norm filter keeps [0.25, 7.5]: row 3 out; row 2 scaled
    gradients = th.tensor([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [10.0, 0.0]], dtype=th.float64)
    rule = SignGuard()
    out = rule(gradients)
    np.testing.assert_allclose(out.numpy(), [(1 + 2 + 2.5) / 3, 0.0], rtol=1e-12)
    assert rule.selected.tolist() == [True, True, True, False]


def test_no_row_near_the_median_signs_falls_back_to_the_norm_filter():
    gradients = th.tensor([[1.0, 1, 1, 1], [-1.0, -1, -1, -1], [1.0, -1, 0, 0]], dtype=th.float64)
    rule = SignGuard()
    out = rule(gradients)
    # sign statistics (1, 0, 0), (0, 0, 1), (0.25, 0.5, 0.25): median (0.25, 0, 0.25), all > 0.05 away
    np.testing.assert_allclose(out.numpy(), [1 / 3, -1 / 3, 0.0, 0.0], rtol=1e-12)
    assert rule.selected.all()


def test_radius_widens_the_sign_filter():
    gradients = th.tensor([[1.0, -1, 1, -1], [1.0, -1, 1, -1], [1.0, 1, 1, -1]], dtype=th.float64)
    narrow, wide = SignGuard(radius=0.05), SignGuard(radius=0.5)
    narrow(gradients)
    wide(gradients)
    # row 2 is 3/4 positive: sqrt(2) / 4 = 0.354 from the median (1/2, 0, 1/2)
    assert narrow.selected.tolist() == [True, True, False]
    assert wide.selected.tolist() == [True, True, True]


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(radius=0.0), "radius must be a finite number > 0"),
        (dict(radius=float("nan")), "radius must be a finite number > 0"),
        (dict(lower=-1.0), "lower must be a finite number > 0"),
        (dict(lower=2.0, upper=1.5), r"upper must be > lower \(2.0\)"),
    ],
)
def test_bad_parameters_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SignGuard(**kwargs)


def test_tolerates_a_minority_and_refuses_more():
    assert SignGuard().max_faulty(5) == 2 and SignGuard().max_faulty(4) == 1
    with pytest.raises(ValueError, match="tolerates at most 2"):
        small_model(aggregation="sign_guard", faults={0: "sign_flip", 1: "sign_flip", 2: "sign_flip"})


class _Kept(FedCallback):
    def __init__(self, rule: SignGuard) -> None:
        super().__init__()
        self.rule = rule
        self.kept: list[list[bool]] = []

    def _on_aggregation(self, data) -> None:
        self.kept.append(self.rule.selected.tolist())


def test_fedpg_drops_a_little_is_enough_every_epoch_and_save_load_continues_exactly():
    model = small_model(aggregation="sign_guard", faults={2: "little_is_enough"})
    recorder = _Kept(model.aggregation_strategy)
    model.learn(total_traces=120, callback=recorder)
    kept = np.array(recorder.kept)
    assert kept.shape[0] >= 3 and not kept[:, 2].any()  # every epoch
    assert kept[:, [0, 1, 3, 4]].mean() >= 0.75  # the honest nodes mostly kept
    loaded = reload_and_continue(model, 40)
    assert repr(loaded.aggregation_strategy) == "SignGuard(radius=0.05, lower=0.1, upper=3.0)"


def test_the_name_gives_the_defaults():
    rule = make_aggregation("sign_guard", radius=0.1)
    assert isinstance(rule, SignGuard) and rule.radius == 0.1
    assert repr(make_aggregation("sign_guard")) == "SignGuard(radius=0.05, lower=0.1, upper=3.0)"
