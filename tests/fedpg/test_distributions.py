"""Tests of sb3_fed.distributions: Beta, batched categorical and hybrid distributions."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from scipy import stats
from stable_baselines3.common.distributions import (
    CategoricalDistribution,
    DiagGaussianDistribution,
    MultiCategoricalDistribution,
)
from torch.distributions import Beta, Categorical
from torch.nn import functional as F

from sb3_fed.distributions import (
    BatchedCategoricalDistribution,
    BetaDistribution,
    HybridDistribution,
    env_to_hybrid,
    hybrid_to_env,
    is_hybrid_action_space,
    make_fed_distribution,
)

M, C = 120, 50


def beta_params(batch: int, dim: int, seed: int = 0, scale: float = 2.0) -> th.Tensor:
    return scale * th.randn(batch, 2 * dim, generator=th.Generator().manual_seed(seed))


def logits(batch: int, n_elements: int, n_levels: int, seed: int = 1) -> th.Tensor:
    return 2.0 * th.randn(batch, n_elements * n_levels, generator=th.Generator().manual_seed(seed))


def reference_beta(params: th.Tensor, dim: int) -> Beta:
    return Beta(1.0 + F.softplus(params[:, :dim]), 1.0 + F.softplus(params[:, dim:]))


# --- Beta ----------------------------------------------------------------------------------


def test_beta_log_prob_and_entropy_match_torch_and_scipy():
    params = beta_params(64, 2)
    actions = th.rand(64, 2, generator=th.Generator().manual_seed(2)) * 0.98 + 0.01
    dist = BetaDistribution(2).proba_distribution(params)
    ref = reference_beta(params, 2)

    assert dist.log_prob(actions).shape == (64,)
    assert th.allclose(dist.log_prob(actions), ref.log_prob(actions).sum(-1), atol=1e-5)
    assert th.allclose(dist.entropy(), ref.entropy().sum(-1), atol=1e-5)

    # Independent float64 reference.
    a, b = ref.concentration1.double().numpy(), ref.concentration0.double().numpy()
    scipy_log_prob = stats.beta.logpdf(actions.double().numpy(), a, b).sum(-1)
    np.testing.assert_allclose(dist.log_prob(actions).numpy(), scipy_log_prob, atol=1e-4)
    np.testing.assert_allclose(dist.entropy().numpy(), stats.beta.entropy(a, b).sum(-1), atol=1e-4)


def test_beta_concentrations_exceed_one():
    dist = BetaDistribution(3).proba_distribution(beta_params(100, 3, scale=10.0))
    assert th.all(dist.distribution.concentration1 >= 1.0)
    assert th.all(dist.distribution.concentration0 >= 1.0)


def test_beta_mode_is_closed_form_and_clamped():
    params = beta_params(50, 2)
    dist = BetaDistribution(2).proba_distribution(params)
    a = 1.0 + F.softplus(params[:, :2].double())
    b = 1.0 + F.softplus(params[:, 2:].double())
    expected = ((a - 1.0) / (a + b - 2.0)).clamp(1e-6, 1 - 1e-6)
    assert th.allclose(dist.mode().double(), expected, atol=1e-6)
    assert th.equal(dist.get_actions(deterministic=True), dist.mode())

    # alpha = beta = 1 in float32 (uniform): the mode is the centre, not NaN.
    flat = BetaDistribution(1).proba_distribution(
        th.tensor([[-200.0, -200.0], [50.0, -200.0], [-200.0, 50.0]])
    )
    mode = flat.mode()
    assert th.allclose(mode, th.tensor([[0.5], [1 - 1e-6], [1e-6]]))


@pytest.mark.parametrize("boundary", [0.0, 1.0])
def test_beta_boundary_actions_have_finite_log_prob(boundary: float):
    dist = BetaDistribution(2).proba_distribution(beta_params(8, 2))
    log_prob = dist.log_prob(th.full((8, 2), boundary))
    assert th.all(th.isfinite(log_prob))


def test_beta_samples_match_distribution():
    th.manual_seed(0)
    params = th.tensor([[0.5, -1.0, 2.0, 0.3]]).repeat(20_000, 1)
    dist = BetaDistribution(2).proba_distribution(params)
    samples = dist.sample().double().numpy()
    assert samples.min() >= 1e-6 and samples.max() <= 1 - 1e-6
    a = (1.0 + F.softplus(params[0, :2])).double().numpy()
    b = (1.0 + F.softplus(params[0, 2:])).double().numpy()
    # Chi-square over 10 equiprobable bins per dimension: 9 dof, 99.9 % quantile 27.9.
    for j in range(2):
        edges = stats.beta.ppf(np.linspace(0, 1, 11), a[j], b[j])
        counts, _ = np.histogram(samples[:, j], bins=edges)
        chi2 = ((counts - 2_000.0) ** 2 / 2_000.0).sum()
        assert chi2 < 27.9, (j, chi2)


def test_beta_from_params_helpers():
    th.manual_seed(0)
    params = beta_params(4, 2)
    dist = BetaDistribution(2)
    actions, log_prob = dist.log_prob_from_params(params)
    assert actions.shape == (4, 2) and log_prob.shape == (4,)
    assert th.allclose(log_prob, dist.log_prob(actions))
    assert th.equal(dist.actions_from_params(params, deterministic=True), dist.mode())


# --- Batched categorical -------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [th.float64, th.float32])
def test_batched_categorical_matches_sum_of_torch_categoricals(dtype: th.dtype):
    raw = logits(16, M, C).to(dtype)
    actions = th.randint(0, C, (16, M), generator=th.Generator().manual_seed(3))
    dist = BatchedCategoricalDistribution(M, C).proba_distribution(raw)
    refs = [Categorical(logits=raw[:, m * C : (m + 1) * C]) for m in range(M)]
    ref_log_prob = sum(ref.log_prob(actions[:, m]) for m, ref in enumerate(refs))
    ref_entropy = sum(ref.entropy() for ref in refs)
    # Sums of 120 terms near -700: float32 resolves them only to ~6e-5, so 1e-5 is asserted
    # absolutely in float64 and relatively (1e-6, a few ulps) in float32.
    atol, rtol = (1e-5, 0.0) if dtype == th.float64 else (0.0, 1e-6)

    log_prob = dist.log_prob(actions)
    assert log_prob.shape == (16,) and log_prob.dtype == dtype
    assert th.allclose(log_prob, ref_log_prob, atol=atol, rtol=rtol)
    assert th.allclose(dist.log_prob(actions.to(dtype)), ref_log_prob, atol=atol, rtol=rtol)
    assert th.allclose(dist.entropy(), ref_entropy, atol=atol, rtol=rtol)
    # SB3's looped implementation agrees too.
    sb3 = MultiCategoricalDistribution([C] * M).proba_distribution(raw)
    assert th.allclose(log_prob, sb3.log_prob(actions), atol=atol, rtol=rtol)


def test_batched_categorical_sampling_frequencies():
    th.manual_seed(0)
    probs = th.tensor(
        [[0.5, 0.2, 0.15, 0.1, 0.05], [0.05, 0.05, 0.1, 0.3, 0.5], [0.0, 0.25, 0.25, 0.25, 0.25]]
    )
    raw = probs.clamp_min(1e-30).log().reshape(1, -1).repeat(20_000, 1)
    samples = BatchedCategoricalDistribution(3, 5).proba_distribution(raw).sample()
    assert samples.shape == (20_000, 3) and samples.dtype == th.int64
    counts = F.one_hot(samples, 5).sum(0).double()
    expected = 20_000 * probs.double()
    assert counts[2, 0] == 0  # a zero-probability level is never drawn
    # Chi-square per element over the levels with p > 0: <= 4 dof, 99.9 % quantile 18.5.
    for m in range(3):
        keep = expected[m] > 0
        chi2 = ((counts[m, keep] - expected[m, keep]) ** 2 / expected[m, keep]).sum()
        assert chi2 < 18.5, (m, chi2)


def test_batched_categorical_mode_is_argmax():
    raw = logits(8, M, C)
    dist = BatchedCategoricalDistribution(M, C).proba_distribution(raw)
    assert th.equal(dist.mode(), raw.reshape(8, M, C).argmax(-1))
    assert th.equal(dist.actions_from_params(raw, deterministic=True), dist.mode())
    assert dist.sample().shape == (8, M)


def test_sigmoid_output_caps_probability():
    cap = math.e / (math.e + C - 1)
    extreme = th.full((2, M, C), -100.0)
    extreme[:, :, 7] = 100.0
    capped = BatchedCategoricalDistribution(M, C, output_activation="sigmoid").proba_distribution(
        extreme.flatten(1)
    )
    assert cap == pytest.approx(0.05256, abs=1e-5)
    assert capped.probs.max().item() == pytest.approx(cap, abs=1e-6)
    assert th.equal(capped.mode(), th.full((2, M), 7))

    random = BatchedCategoricalDistribution(M, C, output_activation="sigmoid").proba_distribution(
        10 * logits(4, M, C)
    )
    assert random.probs.max().item() <= cap + 1e-6
    plain = BatchedCategoricalDistribution(M, C).proba_distribution(extreme.flatten(1))
    assert plain.probs.max().item() == pytest.approx(1.0)


def test_unknown_output_activation_raises():
    with pytest.raises(ValueError, match="output_activation"):
        BatchedCategoricalDistribution(M, C, output_activation="relu")


# --- Hybrid --------------------------------------------------------------------------------


def hybrid_params(batch: int) -> th.Tensor:
    return th.cat([beta_params(batch, 2), logits(batch, M, C)], dim=1)


def test_hybrid_is_sum_of_parts():
    params = hybrid_params(16)
    th.manual_seed(0)
    dist = HybridDistribution(2, M, C).proba_distribution(params)
    actions = dist.sample()
    assert actions.shape == (16, 2 + M) and actions.dtype == th.float32
    beta = BetaDistribution(2).proba_distribution(params[:, :4])
    cat = BatchedCategoricalDistribution(M, C).proba_distribution(params[:, 4:])
    assert th.allclose(
        dist.log_prob(actions), beta.log_prob(actions[:, :2]) + cat.log_prob(actions[:, 2:]), atol=1e-5
    )
    assert th.allclose(dist.entropy(), beta.entropy() + cat.entropy(), atol=1e-5)
    # Phase indices survive the float representation exactly.
    assert th.equal(actions[:, 2:], actions[:, 2:].round())
    assert actions[:, 2:].min() >= 0 and actions[:, 2:].max() <= C - 1


def test_hybrid_mode_and_boundaries():
    params = hybrid_params(4)
    dist = HybridDistribution(2, M, C).proba_distribution(params)
    mode = dist.mode()
    assert th.equal(mode[:, :2], BetaDistribution(2).proba_distribution(params[:, :4]).mode())
    assert th.equal(mode[:, 2:].long(), params[:, 4:].reshape(4, M, C).argmax(-1))
    boundary = mode.clone()
    boundary[:2, :2] = 0.0
    boundary[2:, :2] = 1.0
    assert th.all(th.isfinite(dist.log_prob(boundary)))


def test_hybrid_log_prob_gradient_reaches_every_head_output():
    params = hybrid_params(32).requires_grad_(True)
    th.manual_seed(0)
    dist = HybridDistribution(2, M, C)
    actions, log_prob = dist.log_prob_from_params(params)
    assert not actions.requires_grad
    log_prob.sum().backward()
    assert params.grad is not None and th.all(th.isfinite(params.grad))
    assert th.all(params.grad.abs().sum(0) > 0)


def test_hybrid_sigmoid_option_is_forwarded():
    dist = HybridDistribution(2, M, C, output_activation="sigmoid").proba_distribution(50 * hybrid_params(2))
    assert dist.ris_dist.probs.max().item() <= math.e / (math.e + C - 1) + 1e-6


# --- factory and conversions ---------------------------------------------------------------


def test_make_fed_distribution(hybrid_action_space):
    hybrid = make_fed_distribution(hybrid_action_space, output_activation="sigmoid")
    assert isinstance(hybrid, HybridDistribution)
    assert (hybrid.flight_dim, hybrid.n_elements, hybrid.n_levels) == (2, M, C)
    assert hybrid.output_activation == "sigmoid" and hybrid.n_params == 4 + M * C
    assert isinstance(make_fed_distribution(spaces.Box(-1, 1, (3,))), DiagGaussianDistribution)
    assert isinstance(make_fed_distribution(spaces.Discrete(4)), CategoricalDistribution)
    assert isinstance(make_fed_distribution(spaces.MultiDiscrete([3, 4])), MultiCategoricalDistribution)


@pytest.mark.parametrize(
    "space",
    [
        spaces.Dict({"flight": spaces.Box(0, 1, (2,)), "phase": spaces.MultiDiscrete([4] * 3)}),
        spaces.Dict({"flight": spaces.Box(-1, 1, (2,)), "ris": spaces.MultiDiscrete([4] * 3)}),
        spaces.Dict({"flight": spaces.Box(0, 1, (2,)), "ris": spaces.MultiDiscrete([4, 5, 4])}),
        spaces.Dict({"flight": spaces.Box(0, 1, (2,)), "ris": spaces.Discrete(4)}),
    ],
)
def test_make_fed_distribution_rejects_other_dicts(space):
    assert not is_hybrid_action_space(space)
    with pytest.raises(ValueError, match=r"flight|ris|hybrid"):
        make_fed_distribution(space)


def test_hybrid_env_conversions(hybrid_action_space):
    hybrid_action_space.seed(0)
    batch = [hybrid_action_space.sample() for _ in range(3)]
    stacked = {key: np.stack([a[key] for a in batch]) for key in ("flight", "ris")}
    flat = env_to_hybrid(stacked)
    assert flat.shape == (3, 2 + M) and flat.dtype == np.float32

    back = hybrid_to_env(flat)
    assert back["flight"].dtype == np.float32 and back["ris"].dtype == np.int64
    assert back["flight"].shape == (3, 2) and back["ris"].shape == (3, M)
    np.testing.assert_array_equal(back["ris"], stacked["ris"])
    np.testing.assert_array_equal(back["flight"], stacked["flight"])

    single = hybrid_to_env(env_to_hybrid(batch[0]))
    assert single["flight"].shape == (2,) and single["ris"].shape == (M,)
    assert hybrid_action_space.contains(single)
    np.testing.assert_array_equal(single["ris"], batch[0]["ris"])
