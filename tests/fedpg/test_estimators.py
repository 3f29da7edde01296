"""GPOMDP, reward-to-go, importance weights and ESS on hand-built inputs."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch as th

from sb3_fed.estimators import (
    MAX_LOG_WEIGHT,
    NonFiniteGradientError,
    check_finite,
    effective_sample_size,
    flat_grad,
    gpomdp_surrogate,
    gpomdp_weights,
    importance_log_weights,
    importance_weights,
    normalized_advantages,
    reward_to_go,
    set_flat_grad,
)


def _naive_rtg(rewards: np.ndarray, lengths: np.ndarray, gamma: float) -> np.ndarray:
    out = np.zeros_like(rewards)
    for i, length in enumerate(lengths):
        acc = 0.0
        for t in reversed(range(length)):
            acc = rewards[i, t] + gamma * acc
            out[i, t] = acc
    return out


@pytest.mark.parametrize("horizon", [1, 2, 5, 8, 13, 31])
@pytest.mark.parametrize("gamma", [1.0, 0.99, 0.5])
def test_reward_to_go_matches_recursion(horizon, gamma):
    rng = np.random.default_rng(horizon)
    rewards = rng.normal(size=(4, horizon))
    lengths = np.array([horizon, max(1, horizon - 1), 1, max(1, horizon // 2)])
    mask = np.arange(horizon)[None, :] < lengths[:, None]
    rewards_t = th.tensor(rewards, dtype=th.float64)
    rtg = reward_to_go(rewards_t, th.tensor(mask), gamma).numpy()
    np.testing.assert_allclose(rtg, _naive_rtg(rewards * mask, lengths, gamma), rtol=1e-12, atol=1e-12)
    assert np.all(rtg[~mask] == 0.0)


def test_normalized_advantages_per_trajectory():
    values = th.tensor([[1.0, 2.0, 3.0, 4.0], [5.0, 7.0, 0.0, 0.0], [3.0, 0.0, 0.0, 0.0]])
    mask = th.tensor([[True] * 4, [True, True, False, False], [True, False, False, False]])
    adv = normalized_advantages(values, mask, eps=1e-8)
    # trace 0: mean 2.5, population std sqrt(1.25)
    np.testing.assert_allclose(adv[0].numpy(), (np.arange(1, 5) - 2.5) / (np.sqrt(1.25) + 1e-8), rtol=1e-6)
    # trace 1: two steps: -1, +1
    np.testing.assert_allclose(adv[1, :2].numpy(), [-1.0, 1.0], rtol=1e-6)
    # a one-step trace has a constant reward-to-go: eps keeps it at 0 instead of 0/0
    assert adv[2, 0].item() == 0.0
    assert th.all(adv[~mask] == 0.0)


def test_gpomdp_weights_paper_form():
    rewards = th.tensor([[1.0, 0.0, 2.0]])
    mask = th.ones(1, 3, dtype=th.bool)
    w = gpomdp_weights(rewards, mask, gamma=0.5, normalize=False)
    # R_hat = [1 + 0.5*0 + 0.25*2, 0 + 0.5*2, 2]
    np.testing.assert_allclose(w.numpy(), [[1.5, 1.0, 2.0]])
    w_disc = gpomdp_weights(rewards, mask, gamma=0.5, normalize=False, discount_weighting=True)
    np.testing.assert_allclose(w_disc.numpy(), [[1.5, 0.5, 0.5]])
    w_norm = gpomdp_weights(rewards, mask, gamma=0.5)
    assert abs(w_norm.sum().item()) < 1e-6
    assert not w_norm.requires_grad


# --- GPOMDP against the exact policy gradient of a small chain MDP -----------------------------

N_STATES, N_ACTIONS, HORIZON, GAMMA, P_MOVE = 3, 2, 4, 0.9, 0.8


def _reward(state: th.Tensor, action: th.Tensor) -> th.Tensor:
    # the further right the better, a small cost for trying to move
    return state.double() / (N_STATES - 1) - 0.1 * action.double()


def _exact_objective(logits: th.Tensor) -> th.Tensor:
    """J = E[sum_t gamma^t r_t] by enumerating every (action, move-success) sequence."""
    log_pi = th.log_softmax(logits, dim=-1)
    total = logits.new_zeros(())
    for actions in itertools.product(range(N_ACTIONS), repeat=HORIZON):
        for moves in itertools.product([0, 1], repeat=HORIZON):
            state, log_p, ret = 0, logits.new_zeros(()), logits.new_zeros(())
            for t, (a, moved) in enumerate(zip(actions, moves)):
                log_p = log_p + log_pi[state, a]
                p_move = P_MOVE if a == 1 else 0.0
                p_outcome = p_move if moved else 1.0 - p_move
                if p_outcome == 0.0:
                    log_p = log_p + float("-inf")
                else:
                    log_p = log_p + math.log(p_outcome)
                ret = ret + GAMMA**t * _reward(th.tensor(state), th.tensor(a))
                if a == 1 and moved:
                    state = min(state + 1, N_STATES - 1)
            total = total + th.exp(log_p) * ret
    return total


def test_gpomdp_matches_exact_gradient_of_chain_mdp():
    gen = th.Generator().manual_seed(0)
    logits = th.randn(N_STATES, N_ACTIONS, generator=gen, dtype=th.float64) * 0.5
    exact = th.autograd.functional.jacobian(_exact_objective, logits)

    # Sample 400k traces in parallel (vectorised over traces, a loop over the 3 steps).
    n = 400_000
    params = logits.clone().requires_grad_(True)
    states = th.zeros(n, dtype=th.long)
    log_probs, rewards = [], []
    probs = th.softmax(logits, dim=-1)
    for _ in range(HORIZON):
        actions = th.multinomial(probs[states], 1, generator=gen).squeeze(1)
        log_probs.append(th.log_softmax(params, dim=-1)[states, actions])
        rewards.append(_reward(states, actions))
        moved = (actions == 1) & (th.rand(n, generator=gen, dtype=th.float64) < P_MOVE)
        states = th.where(moved, (states + 1).clamp(max=N_STATES - 1), states)
    log_probs_t = th.stack(log_probs, dim=1)
    rewards_t = th.stack(rewards, dim=1)
    mask = th.ones(n, HORIZON, dtype=th.bool)

    weights = gpomdp_weights(rewards_t, mask, GAMMA, normalize=False, discount_weighting=True)
    loss = gpomdp_surrogate(log_probs_t, weights, mask).mean()
    (grad,) = th.autograd.grad(loss, params)
    estimate = -grad  # the surrogate is a loss: its gradient is minus the policy gradient

    # |exact| entries are 0.009-0.32. Measured Monte Carlo standard error of an entry at
    # n = 400k: at most 7e-4 (observed max error 6.9e-4), so the tolerance 3e-3 is about 4 SE.
    assert th.max(th.abs(estimate - exact)).item() < 3e-3, (estimate, exact)
    cosine = th.dot(estimate.flatten(), exact.flatten()) / (estimate.norm() * exact.norm())
    assert cosine.item() > 0.999


# --- importance weights -----------------------------------------------------------------------


def test_importance_weights_identical_policies_are_one():
    log_probs = th.randn(6, 5)
    mask = th.ones(6, 5, dtype=th.bool)
    mask[2, 3:] = False
    for mode in ("trajectory", "per_step"):
        log_w = importance_log_weights(log_probs, log_probs.clone(), mask, mode)
        weights = importance_weights(log_w, clip=10.0)
        assert th.all(weights[mask] == 1.0) if mode == "per_step" else th.all(weights == 1.0)
    assert effective_sample_size(th.ones(6)) == pytest.approx(6.0)


def test_importance_weights_finite_for_huge_log_ratio():
    log_w = th.tensor([1e6, 50.0, 0.0, -1e6, float("inf")])
    clipped = importance_weights(log_w, clip=10.0)
    assert th.all(th.isfinite(clipped))
    np.testing.assert_allclose(clipped.numpy(), [10.0, 10.0, 1.0, 0.0, 10.0], rtol=1e-6)
    unclipped = importance_weights(log_w, clip=None)
    assert th.all(th.isfinite(unclipped))
    assert unclipped[0].item() == pytest.approx(math.exp(MAX_LOG_WEIGHT), rel=1e-5)
    # huge log-ratios from real log-probabilities (float32)
    target = th.full((3, 4), 0.0)
    behaviour = th.full((3, 4), -1e5)
    w = importance_weights(importance_log_weights(target, behaviour, th.ones(3, 4, dtype=th.bool)), clip=5.0)
    assert th.all(w == 5.0)
    assert effective_sample_size(w) == pytest.approx(3.0)


def test_per_step_weights_are_prefix_ratios():
    target = th.tensor([[0.0, -1.0, -2.0]])
    behaviour = th.tensor([[-0.5, -0.5, -0.5]])
    mask = th.tensor([[True, True, False]])
    log_w = importance_log_weights(target, behaviour, mask, "per_step")
    np.testing.assert_allclose(log_w.numpy(), [[0.5, 0.0, 0.0]])
    traj = importance_log_weights(target, behaviour, mask, "trajectory")
    np.testing.assert_allclose(traj.numpy(), [0.0])
    with pytest.raises(ValueError, match="iw"):
        importance_log_weights(target, behaviour, mask, "bogus")


def test_effective_sample_size():
    assert effective_sample_size(th.tensor([1.0, 1.0, 1.0, 1.0])) == pytest.approx(4.0)
    assert effective_sample_size(th.tensor([1.0, 0.0, 0.0, 0.0])) == pytest.approx(1.0)
    assert effective_sample_size(th.tensor([2.0, 1.0])) == pytest.approx(9.0 / 5.0)
    assert effective_sample_size(th.zeros(3)) == 0.0
    assert effective_sample_size(th.tensor([1e30, 1e30])) == pytest.approx(2.0)


def test_flat_grad_roundtrip_and_keep():
    layer = th.nn.Linear(3, 2)
    loss = (layer(th.ones(1, 3)) ** 2).sum()
    vector = flat_grad(loss, list(layer.parameters()))
    assert vector.shape == (3 * 2 + 2,)
    set_flat_grad(layer.parameters(), vector, keep=[True, False])
    assert layer.weight.grad is not None and layer.bias.grad is None
    np.testing.assert_allclose(layer.weight.grad.flatten().numpy(), vector[:6].numpy())
    with pytest.raises(ValueError, match="entries"):
        set_flat_grad(layer.parameters(), vector[:-1])


def test_check_finite_names_the_stage():
    check_finite(th.ones(3), "node 0, stage 'x'")
    with pytest.raises(NonFiniteGradientError, match=r"node 4, stage 'local gradients'.*1 NaN and 1 inf"):
        check_finite(th.tensor([1.0, float("nan"), float("inf")]), "node 4, stage 'local gradients'")
