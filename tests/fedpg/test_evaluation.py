"""Validation helpers of paper Sec. V.D: per-slot rates over fresh environments, CV and SD."""

from __future__ import annotations

import numpy as np
import pytest

import sagin_envs
from sagin_envs.baselines import AlignedHoverPolicy, RandomPolicy
from sb3_fed import FedPG
from sb3_fed.evaluation import ValidationResult, model_policy, validate, validate_federation

SMALL = {"n_users": 4, "n_elements": 8, "phase_levels": 4, "horizon": 6}


def test_summary_figures_follow_their_definitions():
    rates = np.array([[1.0, 2.0, 3.0, 4.0], [3.0, 4.0, 5.0, 6.0]])
    result = ValidationResult(rates)
    assert result.n_runs == 2
    np.testing.assert_allclose(result.rate_over_time, [2.0, 3.0, 4.0, 5.0])
    assert result.mean_rate == pytest.approx(3.5)
    # per-run means 2.5 and 4.5: std 1.0 (population), mean 3.5
    assert result.cv == pytest.approx(1.0 / 3.5)
    # the mean rate rises by exactly 1 kbps per slot
    assert result.sd == pytest.approx(1.0)
    assert ValidationResult(rates[:, ::-1]).sd == pytest.approx(1.0)  # |slope|
    assert np.isnan(ValidationResult(np.zeros((3, 4))).cv)


def test_validate_plays_fresh_environments_and_is_seeded():
    fed = sagin_envs.make_federation(n_hotspots=2, seed=0, **SMALL)
    first = validate(AlignedHoverPolicy, lambda b: fed.make_vec_env(0, b), n_runs=6, seed=3)
    again = validate(AlignedHoverPolicy, lambda b: fed.make_vec_env(0, b), n_runs=6, seed=3)
    other = validate(AlignedHoverPolicy, lambda b: fed.make_vec_env(0, b), n_runs=6, seed=4)
    assert first.rates_kbps.shape == (6, SMALL["horizon"])
    np.testing.assert_array_equal(first.rates_kbps, again.rates_kbps)
    assert not np.array_equal(first.rates_kbps, other.rates_kbps)
    # runs differ from each other: each is its own fresh environment
    assert len({tuple(row) for row in first.rates_kbps.round(9)}) == 6
    # aligned phases beat random ones by far on the all-ones LoS
    random = validate(RandomPolicy, lambda b: fed.make_vec_env(0, b), n_runs=6, seed=3)
    assert first.mean_rate > 5 * random.mean_rate


def test_validate_federation_runs_each_node_on_its_own_hotspot_with_its_policy():
    fed = sagin_envs.make_federation(n_hotspots=2, seed=0, **SMALL)
    model = FedPG(
        "HybridMlpPolicy", fed, local_batch=2, master_batch=2, policy_kwargs={"net_arch": [8, 8]}, seed=0
    )
    results = validate_federation(lambda n: model_policy(model, node=n), fed, n_runs=4, seed=1)
    assert set(results) == {"node_0", "node_1", "all"}
    np.testing.assert_array_equal(
        results["all"].rates_kbps,
        np.concatenate([results["node_0"].rates_kbps, results["node_1"].rates_kbps]),
    )
    # node 1's result is what node 1's personalised policy gets on node 1's hotspot (seed + 1)
    direct = validate(model_policy(model, node=1), lambda b: fed.make_vec_env(1, b), n_runs=4, seed=2)
    np.testing.assert_array_equal(results["node_1"].rates_kbps, direct.rates_kbps)


def test_n_runs_is_validated():
    fed = sagin_envs.make_federation(n_hotspots=1, seed=0, **SMALL)
    with pytest.raises(ValueError, match="n_runs"):
        validate(RandomPolicy, lambda b: fed.make_vec_env(0, b), n_runs=1)


def test_policies_with_their_own_randomness_repeat():
    fed = sagin_envs.make_federation(n_hotspots=1, seed=0, **SMALL)
    runs = [validate(RandomPolicy, lambda b: fed.make_vec_env(0, b), n_runs=3, seed=5) for _ in range(2)]
    np.testing.assert_array_equal(runs[0].rates_kbps, runs[1].rates_kbps)
