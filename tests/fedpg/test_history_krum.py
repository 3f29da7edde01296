"""HistoryKrum: hand-computed records, the senders' mapping, and FedPG with a sign flipper."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from small_federation import reload_and_continue, small_model

from sb3_fed.aggregation import HistoryKrum, MultiKrum, make_aggregation


def _column(values):
    return th.tensor(values, dtype=th.float64).unsqueeze(1)


def test_history_krum_hand_computed():
    # N = 5, f = 1: scores sum the 2 nearest squared distances; m = 4 nodes kept
    rule = HistoryKrum(beta=0.9)
    rule.setup(5)
    # epoch 1: node 4 far. Scores 5, 2, 2, 5, 113; median 5 -> records 1, 0.4, 0.4, 1, 22.6
    out = rule(_column([0.0, 1.0, 2.0, 3.0, 10.0]))
    np.testing.assert_allclose(rule.suspicion, [1.0, 0.4, 0.4, 1.0, 22.6], rtol=1e-12)
    assert rule.selected.tolist() == [True, True, True, True, False]
    assert float(out) == pytest.approx(1.5, rel=1e-12)
    # epoch 2: node 3 is far once. Scores 5, 2, 2, 181, 5 -> relative 1, 0.4, 0.4, 36.2, 1;
    # records 0.9 old + 0.1 new: 1, 0.4, 0.4, 4.52, 20.44 -> node 4 is still the one dropped
    gradients = _column([0.0, 1.0, 2.0, 12.0, 3.0])
    out = rule(gradients)
    np.testing.assert_allclose(rule.suspicion, [1.0, 0.4, 0.4, 4.52, 20.44], rtol=1e-12)
    assert rule.selected.tolist() == [True, True, True, True, False]
    assert float(out) == pytest.approx(3.75, rel=1e-12)
    # Multi-Krum, which judges the epoch alone, drops node 3 instead
    krum = MultiKrum()
    assert float(krum(gradients)) == pytest.approx(1.5, rel=1e-12)
    assert krum.selected.tolist() == [True, True, True, False, True]


def test_beta_zero_is_multi_krum():
    generator = th.Generator().manual_seed(0)
    rule, krum = HistoryKrum(beta=0.0), MultiKrum()
    rule.setup(7)
    for _ in range(5):
        gradients = th.randn(7, 4, generator=generator, dtype=th.float64)
        th.testing.assert_close(rule(gradients), krum(gradients))
        assert rule.selected.tolist() == krum.selected.tolist()


def test_records_follow_the_senders_and_skip_absent_nodes():
    generator = th.Generator().manual_seed(1)
    rule = HistoryKrum(n_byzantine=1, beta=0.5)
    rule.setup(6)
    first = th.randn(6, 3, generator=generator, dtype=th.float64)
    rule(first)
    before = rule.suspicion.copy()
    second = th.randn(5, 3, generator=generator, dtype=th.float64)
    rule.update_senders([0, 1, 2, 3, 5])  # node 4 sent nothing
    rule(second)
    scores = MultiKrum(n_byzantine=1).scores(second).numpy()
    relative = scores / np.median(scores)
    rows = [0, 1, 2, 3, 5]
    np.testing.assert_allclose(rule.suspicion[rows], 0.5 * before[rows] + 0.5 * relative, rtol=1e-12)
    assert rule.suspicion[4] == before[4]
    # the senders hold for one call; a node's first record is its relative score
    fresh = HistoryKrum(n_byzantine=1)
    fresh.setup(6)
    fresh.update_senders([0, 1, 2, 3, 5])
    fresh(second)
    assert np.isnan(fresh.suspicion[4])
    np.testing.assert_allclose(fresh.suspicion[rows], relative, rtol=1e-12)


@pytest.mark.parametrize(
    "call,match",
    [
        (lambda: HistoryKrum(beta=1.0), r"beta must be a number in \[0, 1\), got 1.0"),
        (lambda: HistoryKrum(beta="0.5"), r"beta must be a number in \[0, 1\)"),
        (lambda: HistoryKrum(n_byzantine=2).setup(5), r"n_nodes >= 2 \* n_byzantine \+ 3"),
    ],
)
def test_bad_input_raises_a_clear_error(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_bad_senders_raise_a_clear_error():
    rule = HistoryKrum()
    rule.setup(5)
    rule.update_senders([0, 1, 2])
    with pytest.raises(ValueError, match="5 gradients but 3 senders"):
        rule(th.zeros(5, 2))
    rule.update_senders([0, 1, 2, 3, 7])
    with pytest.raises(ValueError, match=r"senders must lie in \[0, 4\]"):
        rule(th.zeros(5, 2))


def test_identical_gradients_keep_records_finite():
    rule = HistoryKrum()
    rule.setup(5)
    rule(th.zeros(5, 3))
    assert np.all(rule.suspicion == 1.0)
    rule(th.tensor([[0.0], [0.0], [0.0], [0.0], [1.0]]))
    assert np.isfinite(rule.suspicion).all() and rule.suspicion.argmax() == 4


def test_fedpg_finds_the_sign_flipper_and_save_load_continues_exactly():
    model = small_model(aggregation="history_krum", faults={2: "sign_flip"})
    model.learn(total_traces=200)
    rule = model.aggregation_strategy
    assert isinstance(rule, HistoryKrum) and rule.suspicion.argmax() == 2
    assert not rule.selected[2]
    loaded = reload_and_continue(model, 40)
    np.testing.assert_array_equal(loaded.aggregation_strategy.suspicion, model.aggregation_strategy.suspicion)


def test_the_name_gives_the_defaults():
    rule = make_aggregation("history_krum", beta=0.5)
    assert isinstance(rule, HistoryKrum) and rule.beta == 0.5
    assert (
        repr(make_aggregation("history_krum")) == "HistoryKrum(n_byzantine=None, n_selected=None, beta=0.9)"
    )
