"""Credit assignment: the reward each action component's log-likelihood is weighted by (beyond the paper).

The paper's GPOMDP estimator (Sec. IV.A, Eq. (localG)) weights the log-likelihood of the whole
action of step t by the normalised reward-to-go A[t]. When the policy is a product of
independent components given the state, pi(a | s) = prod_k pi_k(a^k | s) (the hybrid action:
Beta flight times categorical phases, :class:`~sb3_fed.distributions.HybridDistribution`), the
score splits, grad log pi(a_t | s_t) = sum_k grad log pi_k(a^k_t | s_t), and each component
can be credited with its own reward:

- ``"joint"`` (:class:`JointCredit`, the paper, the default): every component by A[t], exactly
  :func:`~sb3_fed.estimators.gpomdp_weights` and :func:`~sb3_fed.estimators.gpomdp_surrogate`.
- ``"factored"`` (:class:`FactoredCredit`): the components that the env declares
  ``"immediate"`` (they act on the step's own reward only, e.g. SAGIN's RIS phases) by that
  step's reward with a per-slot batch baseline, :func:`slot_baselined_rewards`; the
  ``"dynamic"`` ones (the flight) by A[t] as in the paper.
- ``"factored-slot"`` (:class:`FactoredCredit` with ``dynamic_baseline="slot"``): the same for
  the immediate components, and the dynamic ones by their reward-to-go with the per-slot batch
  baseline and scale too, (R[i, t] - mean_i' R[i', t]) / std_i' R[i', t]
  (:func:`dynamic_weights`), instead of the paper's per-trajectory normalisation. The paper's
  A[t] subtracts one trace's mean over its own steps, so early steps (a long reward-to-go) get
  positive weights and late ones negative whatever the action did; the per-slot baseline
  compares traces at the same step, which is what says whether a move was better than the
  batch's moves from the same slot.

Why ``"factored"`` estimates the same gradient (GPOMDP's causality argument, per component):
the term of an immediate component b_t and a later reward r[t'], t' > t, is
E[grad log pi_b(b_t | s_t) r[t']]. Given s_t and the other components of a_t, b_t is drawn
independently of them and nothing after step t depends on it (the env's declaration), so
r[t'] is independent of b_t given (s_t, the rest of a_t) and the term is
E[E[grad log pi_b(b_t | s_t) | s_t] E[r[t'] | s_t, rest]] = 0, because the score has zero mean.
Dropping those terms keeps the expectation and removes their variance. With
``normalize=False`` and ``discount_weighting=True`` both rules are unbiased estimators of the
gradient of J = E[sum_t gamma^t r[t]] (tested on a small MDP against the exact gradient).

The env declares its components with an attribute ``action_dynamics`` (see
:func:`sagin_envs.wrappers.action_dynamics`); :func:`make_credit` reads it and refuses
``"factored"`` on an env that declares nothing.

Shapes: K components, B traces, T steps. Weights and component log-likelihoods are (K, B, T)
with a boolean ``mask`` (B, T) of the valid steps; :meth:`CreditAssignment.surrogate` returns
the per-trace loss (B,), as :func:`~sb3_fed.estimators.gpomdp_surrogate` does. The joint rule
has K = 1 ("the whole action"). Sign convention as in :mod:`sb3_fed.estimators`: the surrogate
is a loss, its gradient minus the policy gradient.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import torch as th
from gymnasium import spaces

from sagin_envs.wrappers import ACTION_DYNAMICS_KINDS, action_dynamics
from sb3_fed.estimators import IW_MODES, gpomdp_weights, importance_weights, reward_to_go
from sb3_fed.rollout import TraceBatch, policy_log_probs

CREDIT_RULES = ("joint", "factored", "factored-slot")
#: how the dynamic components' reward-to-go is centred and scaled (``normalize=True``)
DYNAMIC_BASELINES = ("trajectory", "slot")
DYNAMIC, IMMEDIATE = ACTION_DYNAMICS_KINDS

__all__ = [
    "CREDIT_RULES",
    "DYNAMIC_BASELINES",
    "CreditAssignment",
    "FactoredCredit",
    "JointCredit",
    "dynamic_weights",
    "immediate_weights",
    "make_credit",
    "slot_baselined_rewards",
]


def slot_baselined_rewards(rewards: th.Tensor, mask: th.Tensor, eps: float = 1e-8) -> th.Tensor:
    """
    Per-slot batch baseline and scale of the immediate reward (factored credit, beyond the paper).

    b[i, t] = (r[i, t] - mean_{i'} r[i', t]) / (std_{i'} r[i', t] + eps), the mean and the
    population std (ddof = 0) taken over the traces i' still running at step t (``mask[:, t]``).
    The baseline is the same for every trace at t, so it does not bias the estimator (up to
    the O(1/B) effect of including the trace's own reward, as the paper's own normalisation).

    With variable-length traces each slot uses the traces valid there, so late slots that few
    traces reach get a noisier baseline. Where only one trace is valid at t (always with
    B = 1) its reward is its own baseline and its weight is 0: one trace tells nothing about
    which immediate actions were better at that slot. A slot where all valid traces have the
    same reward (e.g. no active user) also gives 0, thanks to ``eps``.

    :param rewards: Rewards r[i, t], shape (B, T).
    :param mask: True on valid steps, shape (B, T).
    :param eps: Added to the std.
    :return: Baselined rewards, shape (B, T), zero on padded steps (detached).
    """
    maskf = mask.to(rewards.dtype)
    count = maskf.sum(dim=0, keepdim=True).clamp_min(1.0)
    valid = th.where(mask, rewards, th.zeros_like(rewards))
    mean = valid.sum(dim=0, keepdim=True) / count
    centred = (valid - mean) * maskf
    std = ((centred**2).sum(dim=0, keepdim=True) / count).sqrt()
    return (centred / (std + eps)).detach()


def immediate_weights(
    rewards: th.Tensor,
    mask: th.Tensor,
    gamma: float,
    normalize: bool = True,
    eps: float = 1e-8,
    discount_weighting: bool = False,
) -> th.Tensor:
    """
    Coefficients of an immediate component's log-likelihood at step t: the step's own reward.

    :param rewards: Rewards, shape (B, T).
    :param mask: True on valid steps, shape (B, T).
    :param gamma: Discount factor in (0, 1] (used only with ``discount_weighting``).
    :param normalize: The per-slot batch baseline and scale of :func:`slot_baselined_rewards`
        (the counterpart of the paper's normalised advantage); False gives the raw r[t].
    :param eps: Added to the std.
    :param discount_weighting: Multiply by gamma^t (the unbiased GPOMDP of E[sum_t gamma^t r[t]]).
    :return: Coefficients, shape (B, T), zero on padded steps (detached).
    """
    if normalize:
        weights = slot_baselined_rewards(rewards, mask, eps)
    else:
        weights = th.where(mask, rewards, th.zeros_like(rewards))
    if discount_weighting:
        steps = th.arange(rewards.shape[-1], dtype=rewards.dtype, device=rewards.device)
        weights = weights * gamma**steps
    return (weights * mask).detach()


def dynamic_weights(
    rewards: th.Tensor,
    mask: th.Tensor,
    gamma: float,
    baseline: str = "trajectory",
    normalize: bool = True,
    eps: float = 1e-8,
    discount_weighting: bool = False,
) -> th.Tensor:
    """
    Coefficients of a dynamic component's log-likelihood at step t: its reward-to-go, centred.

    :param rewards: Rewards, shape (B, T).
    :param mask: True on valid steps, shape (B, T).
    :param gamma: Discount factor in (0, 1].
    :param baseline: ``"trajectory"``: the paper's per-trajectory normalisation of the
        reward-to-go (Sec. IV.A, :func:`~sb3_fed.estimators.gpomdp_weights`); ``"slot"``: the
        per-slot batch baseline and scale of :func:`slot_baselined_rewards` applied to the
        reward-to-go R[i, t] (a baseline that depends on t only, so the estimator keeps its
        expectation up to the O(1/B) effect of the trace's own value, as the paper's).
    :param normalize: Apply the baseline; False gives the raw reward-to-go for either.
    :param eps: Added to the std.
    :param discount_weighting: Multiply by gamma^t (the unbiased GPOMDP of E[sum_t gamma^t r[t]]).
    :return: Coefficients, shape (B, T), zero on padded steps (detached).
    """
    if baseline not in DYNAMIC_BASELINES:
        raise ValueError(f"baseline must be one of {DYNAMIC_BASELINES}, got {baseline!r}")
    if baseline == "trajectory":
        return gpomdp_weights(rewards, mask, gamma, normalize, eps, discount_weighting)
    # the reward-to-go takes the immediate components' per-slot baseline (and raw form)
    return immediate_weights(
        reward_to_go(rewards, mask, gamma), mask, gamma, normalize, eps, discount_weighting
    )


def _components_first(log_probs: th.Tensor) -> th.Tensor:
    # A (B, T) tensor is the joint log-likelihood: one component.
    return log_probs.unsqueeze(0) if log_probs.dim() == 2 else log_probs


class CreditAssignment:
    """
    Which reward weights the log-likelihood of each action component in the GPOMDP estimator.

    Use :func:`make_credit` to build one from a rule name and the env. A credit assignment
    replaces the pair :func:`~sb3_fed.estimators.gpomdp_weights` /
    :func:`~sb3_fed.estimators.gpomdp_surrogate`::

        weights = credit.weights(traces.rewards, traces.mask, gamma)      # (K, B, T)
        log_probs = credit.log_probs(policy, traces)                      # (K, B, T)
        loss = credit.surrogate(log_probs, weights, traces.mask).mean()   # grad = mu (Eq. (localG))

    :param rule: Its name, one of :data:`CREDIT_RULES`.
    :param components: Names of the K components, in the order of the policy's
        ``component_log_probs`` rows.
    :param kinds: ``"dynamic"`` (weighted by the reward-to-go) or ``"immediate"`` (weighted by
        the step's own reward) for each component.
    :param dynamic_baseline: How the dynamic components' reward-to-go is centred, one of
        :data:`DYNAMIC_BASELINES` (see :func:`dynamic_weights`).
    """

    def __init__(
        self,
        rule: str,
        components: Sequence[str],
        kinds: Sequence[str],
        dynamic_baseline: str = "trajectory",
    ):
        if dynamic_baseline not in DYNAMIC_BASELINES:
            raise ValueError(f"dynamic_baseline must be one of {DYNAMIC_BASELINES}, got {dynamic_baseline!r}")
        if rule not in CREDIT_RULES:
            raise ValueError(f"credit must be one of {CREDIT_RULES}, got {rule!r}")
        components, kinds = tuple(components), tuple(kinds)
        if not components or len(components) != len(kinds):
            raise ValueError(
                f"components and kinds must be non-empty and of equal length, got {components} and {kinds}"
            )
        for component, kind in zip(components, kinds):
            if kind not in ACTION_DYNAMICS_KINDS:
                raise ValueError(
                    f"kind of component {component!r} must be one of {ACTION_DYNAMICS_KINDS}, got {kind!r}"
                )
        self.rule = rule
        self.components = components
        self.kinds = kinds
        self.dynamic_baseline = dynamic_baseline

    @property
    def n_components(self) -> int:
        """Number of components K (the first axis of the weights)."""
        return len(self.components)

    @property
    def immediate(self) -> tuple[bool, ...]:
        """Whether each component is credited with the immediate reward."""
        return tuple(kind == IMMEDIATE for kind in self.kinds)

    def __repr__(self) -> str:
        pairs = ", ".join(f"{c}={k}" for c, k in zip(self.components, self.kinds))
        if self.dynamic_baseline != "trajectory":
            pairs += f", dynamic_baseline={self.dynamic_baseline!r}"
        return f"{type(self).__name__}({pairs})"

    # --- estimator ----------------------------------------------------------------------

    def weights(
        self,
        rewards: th.Tensor,
        mask: th.Tensor,
        gamma: float,
        normalize: bool = True,
        eps: float = 1e-8,
        discount_weighting: bool = False,
    ) -> th.Tensor:
        """
        Coefficients of every component's log-likelihood at every step (no gradient flows through them).

        Dynamic components get :func:`dynamic_weights` (the paper's A[t], or the reward-to-go
        with a per-slot baseline under ``dynamic_baseline="slot"``); immediate ones
        :func:`immediate_weights` (r[t] with the per-slot batch baseline of
        :func:`slot_baselined_rewards` when ``normalize``).

        :param rewards: Rewards, shape (B, T).
        :param mask: True on valid steps, shape (B, T).
        :param gamma: Discount factor in (0, 1].
        :param normalize: The paper's per-trajectory normalisation for dynamic components, the
            per-slot batch baseline and scale for immediate ones; False: neither (unbiased form).
        :param eps: Added to the std in both normalisations.
        :param discount_weighting: Multiply by gamma^t (exact GPOMDP of the discounted return).
        :return: Coefficients, shape (K, B, T), zero on padded steps.
        """
        rows: dict[str, th.Tensor] = {}
        if DYNAMIC in self.kinds:
            rows[DYNAMIC] = dynamic_weights(
                rewards, mask, gamma, self.dynamic_baseline, normalize, eps, discount_weighting
            )
        if IMMEDIATE in self.kinds:
            rows[IMMEDIATE] = immediate_weights(rewards, mask, gamma, normalize, eps, discount_weighting)
        return th.stack([rows[kind] for kind in self.kinds])

    def log_probs(self, policy: Any, traces: TraceBatch) -> th.Tensor:
        """
        log pi_k(a^k[t] | s[t]) of every component and step under ``policy``, in one forward pass.

        :param policy: A policy with ``log_prob(obs, actions)``; factored credit needs
            ``component_log_probs(obs, actions) -> (K, n)`` too
            (:meth:`sb3_fed.fedpg.policies.FedPolicy.component_log_probs`).
        :param traces: The traces.
        :return: Shape (K, B, T), zero on padding; differentiable w.r.t. the policy's parameters.
        """
        if self.n_components == 1:
            return policy_log_probs(policy, traces).unsqueeze(0)
        if not hasattr(policy, "component_log_probs"):
            raise ValueError(
                f"credit={self.rule!r} needs a policy with component_log_probs(obs, actions), "
                f"got {type(policy).__name__}"
            )
        declared = getattr(getattr(policy, "action_dist", None), "components", None)
        if declared is not None and tuple(declared) != self.components:
            raise ValueError(
                f"the policy's action components {tuple(declared)} differ from the credit's {self.components}"
            )
        values = policy.component_log_probs(traces.valid_observations(), traces.valid_actions())
        if values.shape[0] != self.n_components:
            raise ValueError(
                f"component_log_probs gave {values.shape[0]} components, the credit has {self.n_components}"
            )
        mask = traces.mask.expand(self.n_components, *traces.mask.shape)
        return values.new_zeros(mask.shape).masked_scatter(mask, values.reshape(-1))

    def surrogate(self, component_log_probs: th.Tensor, weights: th.Tensor, mask: th.Tensor) -> th.Tensor:
        """
        Per-trajectory surrogate loss L_i = -sum_k sum_t W_k[i, t] log pi_k(a^k_{i,t} | s_{i,t}).

        With the joint rule this is :func:`~sb3_fed.estimators.gpomdp_surrogate`; ``L.mean()``
        has gradient mu (Eq. (localG)).

        :param component_log_probs: Shape (K, B, T) from :meth:`log_probs`; the joint rule also
            takes the joint log-likelihood (B, T) or any split of it, since all its components
            share one weight.
        :param weights: Coefficients from :meth:`weights`, shape (K, B, T), possibly multiplied
            by importance weights from :meth:`importance_weights`.
        :param mask: True on valid steps, shape (B, T).
        :return: Loss of each trace, shape (B,).
        """
        log_probs = _components_first(component_log_probs)
        if weights.shape[0] != 1 and log_probs.shape[0] != weights.shape[0]:
            raise ValueError(
                f"credit={self.rule!r} needs the log-likelihood of each of its {weights.shape[0]} components "
                f"{self.components}, shape (K, B, T); got shape {tuple(component_log_probs.shape)}: "
                "use credit.log_probs(policy, traces)"
            )
        terms = th.where(mask, weights * log_probs, th.zeros_like(log_probs))
        return -terms.sum(dim=(0, -1))

    # --- SVRPG correction ---------------------------------------------------------------

    def importance_weights(
        self,
        target_log_probs: th.Tensor,
        behaviour_log_probs: th.Tensor,
        mask: th.Tensor,
        mode: str = "trajectory",
        clip: float | None = None,
    ) -> th.Tensor:
        """
        Importance weight of every component's term, for the snapshot term of the SVRPG correction.

        The master estimates g(theta_tilde) from b traces sampled at theta_m as
        1/b sum_j w_j g(tau_j | theta_tilde) (Eq. (IW)); multiply :meth:`weights` by this tensor
        and pass it with the snapshot's log-likelihoods to :meth:`surrogate`.

        - ``"trajectory"`` (the paper): every term by the whole-trace ratio
          w(tau) = prod_t pi_tilde(a_t | s_t) / pi_m(a_t | s_t). Unbiased for every term.
        - ``"per_step"``: dynamic components by the prefix ratio w_{0:t} = prod_{k <= t} rho_k,
          as the joint estimator (FedPG-BR's convention). Immediate components by
          prod_{k < t} rho^D_k * rho_t, rho^D_k being the ratio of the dynamic components
          alone at step k: the term of step t depends only on (s_t, a_t), whose law under a
          policy involves the dynamic components of the earlier steps and the whole action at
          t, and neither later actions nor earlier immediate components (those change no
          state). That weight is exactly unbiased for the immediate term and drops the
          variance of every other factor. (The joint per-step weight is not exactly unbiased
          for a reward-to-go, whose later rewards follow later actions.)

        Each weight is truncated at ``clip`` (log-weight capped at ``log(clip)``).

        :param target_log_probs: Component log-likelihoods under theta_tilde, shape (K, B, T)
            (or (B, T) for the joint rule).
        :param behaviour_log_probs: The same under the policy that sampled the traces (theta_m).
        :param mask: True on valid steps, shape (B, T).
        :param mode: One of :data:`~sb3_fed.estimators.IW_MODES`.
        :param clip: Truncation level (>= 1), or None.
        :return: Weights, shape (K, B, T), zero on padded steps (detached).
        """
        if mode not in IW_MODES:
            raise ValueError(f"iw mode must be one of {IW_MODES}, got {mode!r}")
        target = _components_first(target_log_probs)
        behaviour = _components_first(behaviour_log_probs)
        if target.shape != behaviour.shape:
            raise ValueError(
                f"target and behaviour log-probs must have the same shape, got {tuple(target.shape)} "
                f"and {tuple(behaviour.shape)}"
            )
        n_rows = target.shape[0]
        if n_rows not in (1, self.n_components):
            raise ValueError(f"expected 1 or {self.n_components} components, got {n_rows}")
        delta = th.where(mask, target - behaviour, th.zeros_like(target)).detach()
        total = delta.sum(dim=0)
        maskf = mask.to(total.dtype)
        if mode == "trajectory":
            log_w = total.sum(dim=-1, keepdim=True).expand_as(total)
            return (importance_weights(log_w, clip) * maskf).expand(self.n_components, *total.shape)
        prefix = total.cumsum(dim=-1)
        if not any(self.immediate):
            return (importance_weights(prefix, clip) * maskf).expand(self.n_components, *total.shape)
        if n_rows != self.n_components:
            raise ValueError(
                f"per-step weights of credit={self.rule!r} need the log-probs of each of its components "
                f"{self.components}, shape (K, B, T); got {tuple(target_log_probs.shape)}"
            )
        dynamic_rows = [k for k, immediate in enumerate(self.immediate) if not immediate]
        dynamic = delta[dynamic_rows].sum(dim=0)
        # sum_{k < t} log rho^D_k + log rho_t: exclusive prefix of the dynamic ratios, then step t whole.
        causal = dynamic.cumsum(dim=-1) - dynamic + total
        immediate = th.tensor(self.immediate, device=total.device).view(-1, 1, 1)
        log_w = th.where(immediate, causal.unsqueeze(0), prefix.unsqueeze(0))
        return importance_weights(log_w, clip) * maskf


class JointCredit(CreditAssignment):
    """
    The paper's credit (Sec. IV.A, Eq. (localG)): the whole action's log-likelihood by A[t].

    One component, ``"action"``; :meth:`weights`, :meth:`surrogate` and
    :meth:`importance_weights` give what :func:`~sb3_fed.estimators.gpomdp_weights`,
    :func:`~sb3_fed.estimators.gpomdp_surrogate` and
    :func:`~sb3_fed.estimators.importance_log_weights` give.
    """

    def __init__(self) -> None:
        super().__init__("joint", ("action",), (DYNAMIC,))


class FactoredCredit(CreditAssignment):
    """
    Factored credit (beyond the paper): immediate components by r[t], dynamic ones by A[t].

    The estimator, for trace i and step t (normalised form)::

        g(tau_i) = -grad [ sum_t sum_{k dynamic} A_i[t] log pi_k(a^k_{i,t} | s_{i,t})
                         + sum_t sum_{k immediate} b_i[t] log pi_k(a^k_{i,t} | s_{i,t}) ],
        b_i[t] = (r_i[t] - mean_{i'} r_{i'}[t]) / (std_{i'} r_{i'}[t] + eps)

    A[t] being the paper's per-trajectory normalised reward-to-go and the mean and std taken
    over the batch's traces valid at t (:func:`slot_baselined_rewards`). It has the same
    expectation as the paper's estimator (see the module docstring) and less variance.

    With ``dynamic_baseline="slot"`` (the rule ``"factored-slot"``) A_i[t] is replaced by the
    reward-to-go with the per-slot batch baseline and scale,
    (R_i[t] - mean_{i'} R_{i'}[t]) / (std_{i'} R_{i'}[t] + eps) (:func:`dynamic_weights`).

    :param declaration: The env's ``action_dynamics``, e.g.
        ``{"flight": "dynamic", "ris": "immediate"}``, in the order of the policy's
        ``component_log_probs`` rows.
    :param dynamic_baseline: ``"trajectory"`` (the paper's A[t], rule ``"factored"``) or
        ``"slot"`` (rule ``"factored-slot"``).
    """

    def __init__(self, declaration: Mapping[str, str], dynamic_baseline: str = "trajectory") -> None:
        rule = "factored" if dynamic_baseline == "trajectory" else f"factored-{dynamic_baseline}"
        super().__init__(rule, tuple(declaration), tuple(declaration.values()), dynamic_baseline)


def _env_name(env: Any) -> str:
    if isinstance(env, str):
        return env
    spec = getattr(env, "spec", None)
    if spec is None and hasattr(env, "get_attr"):
        try:
            spec = env.get_attr("spec")[0]
        except (AttributeError, IndexError, TypeError):
            spec = None
    if spec is not None and getattr(spec, "id", None):
        return str(spec.id)
    return type(getattr(env, "unwrapped", env)).__name__


def _single_action_space(env: Any) -> spaces.Space:
    if isinstance(env, gym.vector.VectorEnv):
        return env.single_action_space
    return env.action_space


def make_credit(credit: str | CreditAssignment = "joint", env: Any = None) -> CreditAssignment:
    """
    Build the credit assignment named ``credit`` for ``env``.

    :param credit: ``"joint"`` (the paper, default), ``"factored"`` or ``"factored-slot"``
        (beyond the paper), or a :class:`CreditAssignment`, returned as it is.
    :param env: The env whose ``action_dynamics`` declares the components (needed for
        ``"factored"``): an env id, a ``gymnasium.Env`` (wrapped or not), a Gymnasium
        ``VectorEnv`` or an SB3 ``VecEnv`` such as a FedPG model's ``env``.
    :return: The credit assignment; for ``"factored"`` its components follow the env's
        ``Dict`` action space, which is the order of the hybrid policy's component log-probs.
    :raises ValueError: on an unknown rule, or ``"factored"`` on an env that declares nothing,
        whose action space is not a ``Dict``, or whose declaration does not name its keys.
    """
    if isinstance(credit, CreditAssignment):
        return credit
    if credit not in CREDIT_RULES:
        raise ValueError(f"credit must be one of {CREDIT_RULES}, got {credit!r}")
    if credit == "joint":
        return JointCredit()
    if env is None:
        raise ValueError(f"credit={credit!r} needs the env, whose action_dynamics declares the components")
    if isinstance(env, str):
        made = gym.make(env)
        try:
            return make_credit(credit, made)
        finally:
            made.close()
    name = _env_name(env)
    declaration = action_dynamics(env)
    if declaration is None:
        raise ValueError(
            f"credit={credit!r} needs the env to declare which action components affect the next state, "
            f"and {name} declares none. An env declares them with a class attribute action_dynamics "
            f"mapping each key of its Dict action space to {DYNAMIC!r} or {IMMEDIATE!r}, e.g. "
            f"SAGIN-Hotspot-v0's {{'flight': 'dynamic', 'ris': 'immediate'}} (docs/modules/credit.md). "
            "Use credit='joint' (the paper's estimator) for this env."
        )
    action_space = _single_action_space(env)
    if not isinstance(action_space, spaces.Dict):
        raise ValueError(
            f"credit={credit!r} needs a Dict action space with one entry per declared component "
            f"{sorted(declaration)}; {name}'s action space is {action_space} (an action wrapper such as "
            "FlattenHybridAction flattens it: give FedPG the Dict env)"
        )
    keys = list(action_space.spaces)
    if set(keys) != set(declaration):
        raise ValueError(
            f"{name}'s action_dynamics {declaration} must name exactly the keys {keys} of its action space"
        )
    baseline = "slot" if credit == "factored-slot" else "trajectory"
    return FactoredCredit({key: declaration[key] for key in keys}, dynamic_baseline=baseline)
