"""Flight-or-phases decomposition of a hybrid policy: the swapped rows, the coherence, the distances."""

from __future__ import annotations

import numpy as np
import pytest

import sagin_envs
from sagin_envs.baselines import AlignedHoverPolicy
from sb3_fed.decomposition import (
    ROWS,
    decompose_federation,
    decompose_node,
    hybrid_of,
    phase_coherence,
    phase_spread,
)
from sb3_fed.evaluation import validate

# 12 elements of 4 levels: a ramp 0, 1, 2, 3, ... covers three full turns and cancels exactly
SMALL = {"n_users": 4, "n_elements": 12, "phase_levels": 4, "horizon": 8}
NAMES = [name for name, *_ in ROWS]


def test_phase_coherence_by_hand():
    assert phase_coherence(np.zeros((2, 7)), 50) == pytest.approx([1.0, 1.0], abs=1e-12)
    # opposite phases cancel; a quarter turn apart gives |1 + j| / 2
    assert phase_coherence(np.array([0, 25]), 50) == pytest.approx(0.0, abs=1e-12)
    assert phase_coherence(np.array([0, 1]), 4) == pytest.approx(np.sqrt(2) / 2, abs=1e-12)
    # the paper's M = 120, C = 50 with a ramp c_m = m mod 50: two whole turns cancel, 20 levels remain
    ramp = np.arange(120) % 50
    expected = abs(np.sin(np.pi * 20 / 50) / np.sin(np.pi / 50)) / 120
    assert phase_coherence(ramp, 50) == pytest.approx(expected, abs=1e-12)


def test_phase_spread_by_hand():
    same = np.zeros((3, 4, 5), dtype=int)  # 3 slots, 4 runs, 5 elements
    assert phase_spread(same, 4) == 0.0
    one_off = same.copy()
    one_off[0, 1, 2] = 3  # one run of one slot differs in one element: 1/4 for 1 of 15 (slot, element) pairs
    assert phase_spread(one_off, 4) == pytest.approx(0.25 / 15, abs=1e-12)
    # every run its own level: only the most common one (1 of 4 runs) agrees
    distinct = np.broadcast_to(np.arange(4)[None, :, None], (2, 4, 3))
    assert phase_spread(distinct, 4) == pytest.approx(0.75, abs=1e-12)


def _fed():
    return sagin_envs.make_federation(n_hotspots=2, seed=0, statistics_episodes=1, **SMALL)


def _ramp_phases(env_batch: int):
    ramp = np.tile(np.arange(SMALL["n_elements"]) % SMALL["phase_levels"], (env_batch, 1))

    def act(obs, info):
        return {"ris": ramp}

    return act


def test_a_policy_that_is_aligned_hover_matches_it_in_every_row():
    fed = _fed()
    make = lambda b: fed.make_vec_env(0, b)  # noqa: E731
    reference = AlignedHoverPolicy(make(5))
    result = decompose_node(reference, make, n_runs=5, seed=11)
    rates = [result.rates_kbps[name] for name in NAMES]
    assert rates == [rates[0]] * 4  # the same actions on the same environments: equal to the bit
    assert result.coherence == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_array_equal(result.distance_m["learned"], result.distance_m["aligned-hover"])
    assert result.distance_m["learned"].shape == (SMALL["horizon"],)
    # aligned-hover's phases are the same in every state, its flight follows the users
    assert result.phase_spread == 0.0 and result.flight_spread > 0.01


def test_each_row_takes_its_half_from_the_named_policy():
    """Aligned flight with cancelling phases: only the phases are wrong, and the rows say so."""
    fed = _fed()
    make = lambda b: fed.make_vec_env(1, b)  # noqa: E731
    reference = AlignedHoverPolicy(make(6))
    policy = hybrid_of(reference, _ramp_phases(6))
    result = decompose_node(policy, make, n_runs=6, seed=3)
    rates = result.rates_kbps
    assert rates["learned"] == rates["aligned flight, learned phases"]
    assert rates["learned flight, equal phases"] == rates["aligned-hover"]
    assert rates["learned"] == validate(policy, make, n_runs=6, seed=3).mean_rate
    assert rates["aligned-hover"] == validate(AlignedHoverPolicy, make, n_runs=6, seed=3).mean_rate
    # cancelling phases lose the coherent LoS sum: far below equal phases
    assert rates["learned"] < 0.5 * rates["aligned-hover"]
    assert result.coherence == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_array_equal(result.distance_m["learned"], result.distance_m["aligned-hover"])


def test_a_flight_that_never_moves_is_told_apart_from_aligned_hover():
    fed = _fed()
    make = lambda b: fed.make_vec_env(0, b)  # noqa: E731
    reference = AlignedHoverPolicy(make(5))

    def hover(obs, info):
        action = reference(obs, info)
        return {"flight": np.zeros_like(action["flight"]), "ris": action["ris"]}  # distance 0: stays put

    result = decompose_node(hover, make, n_runs=5, seed=0)
    assert result.flight_spread == 0.0  # open loop: the same flight whatever the state
    learned, aligned = result.distance_m["learned"], result.distance_m["aligned-hover"]
    assert learned[0] == pytest.approx(aligned[0])  # the same start
    assert aligned[-1] < learned[-1]
    assert result.rates_kbps["learned"] == result.rates_kbps["learned flight, equal phases"]
    assert result.rates_kbps["aligned flight, learned phases"] == result.rates_kbps["aligned-hover"]
    summary = result.summary()
    assert summary["phase_coherence"] == pytest.approx(1.0)
    assert summary["distance_m_last_learned"] == pytest.approx(float(learned[-1]))


def test_the_federation_seeds_each_node_like_validate_federation():
    fed = _fed()
    rows = decompose_federation(lambda n: AlignedHoverPolicy(fed.make_vec_env(n, 3)), fed, n_runs=3, seed=5)
    assert len(rows) == 2
    for n, row in enumerate(rows):
        alone = validate(AlignedHoverPolicy, lambda b, n=n: fed.make_vec_env(n, b), n_runs=3, seed=5 + n)
        assert row.rates_kbps["aligned-hover"] == alone.mean_rate
