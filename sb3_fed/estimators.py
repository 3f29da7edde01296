"""Policy-gradient estimators: GPOMDP, reward-to-go, importance weights (paper Sec. IV.A, IV.C).

Every function works on padded batches of B traces of up to T steps: tensors of shape
(B, T) with a boolean ``mask`` that is True on the steps a trace really took (variable-length
episodes such as CartPole's end early; the later steps are padding).

- :func:`reward_to_go`: the discounted reward-to-go R_hat[t] = sum_{t' >= t} gamma^(t'-t) r[t']
  (paper, equation after Eq. (localG)).
- :func:`normalized_advantages`: A[t] = (R_hat[t] - mean_t R_hat) / (std_t R_hat + eps), per
  trajectory, over its own valid steps (paper's normalised advantage; ``eps`` avoids 0/0 for a
  constant reward-to-go, e.g. a one-step trace).
- :func:`gpomdp_weights` and :func:`gpomdp_surrogate`: the GPOMDP estimator
  g(tau) = -grad sum_t A[t] log pi(a_t | s_t) written as a surrogate loss whose gradient is g
  (paper Eq. (localG): mu = 1/B sum_i g(tau_i)). With ``normalize=False`` and
  ``discount_weighting=True`` the estimator is the unbiased GPOMDP of Baxter and Bartlett (2001)
  for J = E[sum_t gamma^t r_t]; the paper's form (normalised, no gamma^t factor) is the default.
- :func:`importance_log_weights`, :func:`importance_weights` and :func:`effective_sample_size`:
  the SVRPG importance weight w(tau | theta_m, theta_tilde) = p(tau | theta_tilde) / p(tau | theta_m)
  of Eq. (IW), computed in log space: the environment's transition probabilities cancel, so
  log w = sum_t [log pi_tilde(a_t | s_t) - log pi_m(a_t | s_t)]. ``"trajectory"`` (the paper) uses
  the whole-trace ratio; ``"per_step"`` (FedPG-BR style) uses the ratio of the prefix up to t for
  the term of step t. Weights are truncated at ``clip`` (log-weight capped at ``log(clip)``).
- :func:`flat_grad` and :func:`set_flat_grad`: gradients as one flat vector (the mu_n, v_m of
  Algorithm 1) and back into ``.grad``.

Sign convention: like the paper, a gradient "g" here is the gradient of a *loss* (minus the
policy gradient), so ``optimizer.step()`` with ``.grad = g`` ascends J.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import torch as th

IW_MODES = ("trajectory", "per_step")

# exp(80) is about 5.5e34, below float32's max (3.4e38): weights stay finite even without truncation.
MAX_LOG_WEIGHT = 80.0


def reward_to_go(rewards: th.Tensor, mask: th.Tensor, gamma: float) -> th.Tensor:
    """
    Discounted reward-to-go R_hat[t] = sum_{t' = t}^{T_i - 1} gamma^(t' - t) r[t'] of every trace.

    Computed with a parallel suffix scan (log2(T) vectorised passes, no loop over steps):
    after the pass with shift k every entry holds the discounted sum of the next 2k rewards.
    Only positive powers gamma^k <= 1 appear, so it is as stable as the plain recursion.

    :param rewards: Rewards, shape (B, T).
    :param mask: True on valid steps, shape (B, T); padded rewards are ignored.
    :param gamma: Discount factor in (0, 1].
    :return: Reward-to-go, shape (B, T), zero on padded steps.
    """
    rtg = th.where(mask, rewards, th.zeros_like(rewards))
    horizon = rtg.shape[-1]
    shift = 1
    while shift < horizon:
        shifted = th.zeros_like(rtg)
        shifted[..., :-shift] = rtg[..., shift:]
        rtg = rtg + (gamma**shift) * shifted
        shift *= 2
    return rtg * mask


def normalized_advantages(values: th.Tensor, mask: th.Tensor, eps: float = 1e-8) -> th.Tensor:
    """
    Per-trajectory normalisation A[t] = (x[t] - mean_t x) / (std_t x + eps) over each trace's valid steps.

    The std is the population std (ddof = 0) over the trace's own steps, as the paper's
    ``std_{t in T}``; ``eps`` is added to the std, so a trace whose reward-to-go is constant
    (for example a one-step trace) gets A = 0 instead of 0/0.

    :param values: Reward-to-go (or any per-step signal), shape (B, T).
    :param mask: True on valid steps, shape (B, T).
    :param eps: Added to the standard deviation.
    :return: Normalised values, shape (B, T), zero on padded steps.
    """
    maskf = mask.to(values.dtype)
    count = maskf.sum(dim=-1, keepdim=True).clamp_min(1.0)
    mean = (values * maskf).sum(dim=-1, keepdim=True) / count
    centred = (values - mean) * maskf
    std = ((centred**2).sum(dim=-1, keepdim=True) / count).sqrt()
    return centred / (std + eps)


def gpomdp_weights(
    rewards: th.Tensor,
    mask: th.Tensor,
    gamma: float,
    normalize: bool = True,
    eps: float = 1e-8,
    discount_weighting: bool = False,
) -> th.Tensor:
    """
    Coefficients A[t] that multiply log pi(a_t | s_t) in the GPOMDP estimator (no gradient flows through them).

    :param rewards: Rewards, shape (B, T).
    :param mask: True on valid steps, shape (B, T).
    :param gamma: Discount factor in (0, 1].
    :param normalize: Per-trajectory normalisation of the reward-to-go (the paper's advantage).
    :param eps: Added to the std in the normalisation.
    :param discount_weighting: Multiply by gamma^t (the exact GPOMDP of the discounted return;
        the paper, like most implementations, leaves it out).
    :return: Coefficients, shape (B, T), zero on padded steps.
    """
    weights = reward_to_go(rewards, mask, gamma)
    if normalize:
        weights = normalized_advantages(weights, mask, eps)
    if discount_weighting:
        steps = th.arange(rewards.shape[-1], dtype=rewards.dtype, device=rewards.device)
        weights = weights * gamma**steps
    return (weights * mask).detach()


def gpomdp_surrogate(log_probs: th.Tensor, weights: th.Tensor, mask: th.Tensor) -> th.Tensor:
    """
    Per-trajectory GPOMDP surrogate loss L_i = -sum_t A_i[t] log pi(a_{i,t} | s_{i,t}).

    grad L_i is the paper's g(tau_i | theta) (Sec. IV.A); ``L.mean()`` has gradient mu (Eq. (localG)).

    :param log_probs: log pi(a_t | s_t) of every step, shape (B, T) (padding is ignored).
    :param weights: Coefficients A[t] from :func:`gpomdp_weights`, shape (B, T).
    :param mask: True on valid steps, shape (B, T).
    :return: Loss of each trace, shape (B,).
    """
    return -(th.where(mask, weights * log_probs, th.zeros_like(log_probs))).sum(dim=-1)


def importance_log_weights(
    target_log_probs: th.Tensor,
    behaviour_log_probs: th.Tensor,
    mask: th.Tensor,
    mode: str = "trajectory",
) -> th.Tensor:
    """
    Log importance weights log p(tau | theta_target) - log p(tau | theta_behaviour) (Eq. (IW)).

    :param target_log_probs: log pi_target(a_t | s_t), shape (B, T); for SVRPG the snapshot theta_tilde.
    :param behaviour_log_probs: log pi_behaviour(a_t | s_t) of the policy that sampled the traces
        (theta_m), shape (B, T).
    :param mask: True on valid steps, shape (B, T).
    :param mode: ``"trajectory"``: one weight per trace, shape (B,). ``"per_step"``: the
        cumulative ratio of the prefix up to each step, shape (B, T) (zero on padding).
    :return: Log weights (detached).
    """
    if mode not in IW_MODES:
        raise ValueError(f"iw mode must be one of {IW_MODES}, got {mode!r}")
    diff = th.where(mask, target_log_probs - behaviour_log_probs, th.zeros_like(target_log_probs)).detach()
    if mode == "trajectory":
        return diff.sum(dim=-1)
    return diff.cumsum(dim=-1) * mask


def importance_weights(log_weights: th.Tensor, clip: float | None = None) -> th.Tensor:
    """
    Truncated importance weights min(w, clip) from log weights, without overflow.

    The log weight is capped at ``log(clip)`` before ``exp`` (and at :data:`MAX_LOG_WEIGHT` when
    ``clip`` is None), so a huge log-ratio gives a finite weight; a very negative one gives 0.

    :param log_weights: Log importance weights (any shape).
    :param clip: Truncation level (>= 1), or None for no truncation.
    :return: Weights, same shape, finite unless ``log_weights`` holds NaN.
    """
    cap = MAX_LOG_WEIGHT if clip is None else min(math.log(clip), MAX_LOG_WEIGHT)
    return th.exp(log_weights.clamp(max=cap))


def effective_sample_size(weights: th.Tensor) -> float:
    """
    Kish's effective sample size (sum w)^2 / sum w^2 of a set of importance weights.

    It is b for equal weights and 1 when one weight dominates; computed in log space.

    :param weights: Non-negative weights, shape (b,).
    :return: The ESS (0 if every weight is 0).
    """
    w = weights.detach().double().flatten()
    if w.numel() == 0 or not bool((w > 0).any()):
        return 0.0
    log_w = th.log(w)
    return float(th.exp(2 * th.logsumexp(log_w, 0) - th.logsumexp(2 * log_w, 0)))


def flat_grad(loss: th.Tensor, params: Sequence[th.nn.Parameter]) -> th.Tensor:
    """
    The gradient of ``loss`` w.r.t. ``params`` as one flat vector (params that get no gradient give zeros).

    :param loss: Scalar loss.
    :param params: Parameters, in a fixed order.
    :return: Flat gradient, shape (sum of numel,).
    """
    grads = th.autograd.grad(loss, list(params), allow_unused=True)
    return th.cat([(th.zeros_like(p) if g is None else g).reshape(-1) for g, p in zip(grads, params)])


def set_flat_grad(
    params: Iterable[th.nn.Parameter], vector: th.Tensor, keep: Sequence[bool] | None = None
) -> None:
    """
    Write a flat gradient vector into the ``.grad`` of ``params`` (the inverse of :func:`flat_grad`).

    :param params: Parameters, in the order used to build ``vector``.
    :param vector: Flat gradient.
    :param keep: Optional flags, one per parameter: where False, ``.grad`` is set to None, so
        optimizers such as Adam leave that parameter (and its state) untouched.
    """
    params = list(params)
    total = sum(param.numel() for param in params)
    if total != vector.numel():
        raise ValueError(f"gradient vector has {vector.numel()} entries, the parameters {total}")
    offset = 0
    for index, param in enumerate(params):
        numel = param.numel()
        if keep is None or keep[index]:
            param.grad = vector[offset : offset + numel].view_as(param).clone()
        else:
            param.grad = None
        offset += numel


class NonFiniteGradientError(FloatingPointError):
    """Raised when a gradient, a loss or an importance weight of FedPG is NaN or infinite."""


def check_finite(tensor: th.Tensor, what: str) -> None:
    """
    Raise :class:`NonFiniteGradientError` naming ``what`` (node and stage) if ``tensor`` has NaN or inf.

    :param tensor: The values to check.
    :param what: Where they come from, e.g. ``"node 2, stage 'local gradients' (epoch 7)"``.
    """
    finite = th.isfinite(tensor)
    if not bool(finite.all()):
        n_nan = int(th.isnan(tensor).sum())
        n_inf = int((~finite).sum()) - n_nan
        raise NonFiniteGradientError(
            f"Non-finite values at {what}: {n_nan} NaN and {n_inf} inf of {tensor.numel()} entries. "
            "Training stopped; check the rewards and observations of that node's env, or lower the learning rate."
        )
