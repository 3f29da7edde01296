"""Action distributions for the hybrid UAV-flight / RIS-phase action (paper Sec. IV, V.A).

The paper's policy (Sec. V.A) outputs two Beta distributions for the UAV flight control
(yaw and distance, or a Cartesian step with ``flight="cartesian"``, both in [0, 1]) and
M = 120 Categorical distributions of C = 50 levels for the RIS phase shifts, so it samples 2 + M actions per decision step. This module gives
those distributions as Stable-Baselines3 :class:`~stable_baselines3.common.distributions.Distribution`
subclasses:

- :class:`BetaDistribution`: independent Beta(alpha, beta) per continuous action in [0, 1].
- :class:`BatchedCategoricalDistribution`: M independent categoricals of C levels held as one
  (batch, M, C) tensor; SB3's ``MultiCategoricalDistribution`` builds M torch ``Categorical``
  objects and loops over them, which is several times slower at M = 120.
- :class:`HybridDistribution`: the product of the two, for
  ``Dict({"flight": Box(0, 1, (d,)), "ris": MultiDiscrete([C] * M)})``.

The hybrid action is carried through the policy as one float tensor of shape
(batch, d + M): the flight values first, then the phase indices as floats (exact in
float32 for any realistic C). :func:`hybrid_to_env` and :func:`env_to_hybrid` convert
between that tensor and the env's dict action.
"""

from __future__ import annotations

from typing import Any, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import Distribution, make_proba_distribution
from torch import nn
from torch.distributions import Beta
from torch.nn import functional as F

#: where the RIS phase logits come from: ``"state"`` (the head, the paper), ``"constant"`` (one
#: learned vector) or ``"tied"`` (one learned vector: a row shared by the elements plus their own offsets)
PHASE_LOGITS = ("state", "constant", "tied")
#: the phase-logit sources that are learned vectors, not head outputs
PHASE_VECTORS = ("constant", "tied")
#: the parameters of a learned phase vector (the offsets, then the shared row of ``"tied"``)
PHASE_PARAMETERS = ("phase_logits", "phase_shared_logits")


def check_phase_logits(phase_logits: str, phase_lr_scale: float) -> None:
    """Raise a ``ValueError`` unless ``phase_logits`` is a source of :data:`PHASE_LOGITS` and
    ``phase_lr_scale`` a finite number > 0 that is 1 unless the source is a learned vector.

    :param phase_logits: where the phase logits come from
    :param phase_lr_scale: the phase vector's step size as a multiple of the policy's
    """
    if phase_logits not in PHASE_LOGITS:
        raise ValueError(f"phase_logits must be one of {PHASE_LOGITS}, got {phase_logits!r}")
    if (
        isinstance(phase_lr_scale, bool)
        or not isinstance(phase_lr_scale, int | float)
        or not 0 < phase_lr_scale < np.inf
    ):
        raise ValueError(f"phase_lr_scale must be a finite number > 0, got {phase_lr_scale!r}")
    if phase_lr_scale != 1 and phase_logits not in PHASE_VECTORS:
        raise ValueError(
            f"phase_lr_scale={phase_lr_scale!r} needs phase_logits in {PHASE_VECTORS} (the state-dependent "
            "phase logits share the head's step size)"
        )


def tied_phase_logits(offsets: th.Tensor, shared: th.Tensor | None, n_elements: int) -> th.Tensor:
    """The phase vector z[m, l] = c[l] + b[m, l] of ``phase_logits="tied"`` (just b without c).

    :param offsets: each element's offsets b, shape (M * C,), element by element
    :param shared: the row c shared by the elements, shape (C,), or None (``"constant"``)
    :param n_elements: M
    :return: z, shape (M * C,)
    """
    return offsets if shared is None else offsets + shared.repeat(n_elements)


SelfBetaDistribution = TypeVar("SelfBetaDistribution", bound="BetaDistribution")
SelfBatchedCategoricalDistribution = TypeVar(
    "SelfBatchedCategoricalDistribution", bound="BatchedCategoricalDistribution"
)
SelfHybridDistribution = TypeVar("SelfHybridDistribution", bound="HybridDistribution")

FLIGHT_KEY = "flight"
RIS_KEY = "ris"
OUTPUT_ACTIVATIONS = (None, "sigmoid")


class BetaDistribution(Distribution):
    """
    Independent Beta distributions for continuous actions in [0, 1] (paper Sec. V.A, flight control).

    The linear head outputs ``2 * action_dim`` values ``(x_alpha, x_beta)`` and
    ``alpha = 1 + softplus(x_alpha)``, ``beta = 1 + softplus(x_beta)``: both concentrations
    exceed 1, so every Beta is unimodal and its density vanishes at 0 and 1 instead of
    diverging there. Actions are clamped into ``[epsilon, 1 - epsilon]`` before ``log_prob``
    so that boundary actions (exactly 0 or 1, e.g. given by a user or a baseline) have a
    finite log-likelihood; samples and modes are returned in that same interval.

    :param action_dim: Number of continuous actions.
    :param epsilon: Margin that keeps actions away from the boundaries 0 and 1.
    """

    distribution: Beta

    def __init__(self, action_dim: int, epsilon: float = 1e-6):
        super().__init__()
        self.action_dim = action_dim
        self.epsilon = epsilon
        self._excess_alpha: th.Tensor | None = None
        self._excess_beta: th.Tensor | None = None

    def proba_distribution_net(self, latent_dim: int) -> nn.Module:
        """
        Create the layer that outputs the (pre-softplus) Beta parameters.

        :param latent_dim: Dimension of the last layer of the policy network (before the action layer)
        :return: ``nn.Linear(latent_dim, 2 * action_dim)``; the first half parametrises alpha,
            the second half beta.
        """
        return nn.Linear(latent_dim, 2 * self.action_dim)

    def proba_distribution(self: SelfBetaDistribution, beta_params: th.Tensor) -> SelfBetaDistribution:
        """
        Set the Beta parameters from the output of the linear head.

        :param beta_params: Tensor of shape (batch, 2 * action_dim).
        :return: self
        """
        x_alpha, x_beta = th.split(beta_params, self.action_dim, dim=-1)
        # Kept separately from alpha - 1: in float32, 1 + softplus(x) rounds to 1 for very
        # negative x, and the mode formula needs the excess itself.
        self._excess_alpha = F.softplus(x_alpha)
        self._excess_beta = F.softplus(x_beta)
        self.distribution = Beta(1.0 + self._excess_alpha, 1.0 + self._excess_beta)
        return self

    def _clamp(self, actions: th.Tensor) -> th.Tensor:
        return actions.clamp(self.epsilon, 1.0 - self.epsilon)

    def log_prob(self, actions: th.Tensor) -> th.Tensor:
        """
        Log-likelihood of the actions, summed over action dimensions.

        :param actions: Tensor of shape (batch, action_dim) with values in [0, 1].
        :return: Tensor of shape (batch,).
        """
        return self.distribution.log_prob(self._clamp(actions)).sum(dim=-1)

    def entropy(self) -> th.Tensor:
        """
        :return: Differential entropy summed over action dimensions, shape (batch,).
        """
        return self.distribution.entropy().sum(dim=-1)

    def sample(self) -> th.Tensor:
        """
        :return: A sample of shape (batch, action_dim), clamped into [epsilon, 1 - epsilon].
        """
        return self._clamp(self.distribution.sample())

    def mode(self) -> th.Tensor:
        """
        The mode ``(alpha - 1) / (alpha + beta - 2)`` of each Beta (alpha, beta > 1).

        :return: Tensor of shape (batch, action_dim), clamped into [epsilon, 1 - epsilon].
        """
        assert self._excess_alpha is not None and self._excess_beta is not None, (
            "call proba_distribution first"
        )
        total = self._excess_alpha + self._excess_beta
        # Both excesses underflow to 0 only when alpha = beta = 1 numerically, i.e. the
        # uniform distribution, whose centre 0.5 is the natural deterministic action.
        mode = th.where(total > 0, self._excess_alpha / total.clamp_min(th.finfo(total.dtype).tiny), 0.5)
        return self._clamp(mode)

    def actions_from_params(self, beta_params: th.Tensor, deterministic: bool = False) -> th.Tensor:
        """
        :param beta_params: Output of the linear head, shape (batch, 2 * action_dim).
        :param deterministic: Return the mode instead of a sample.
        :return: Actions of shape (batch, action_dim).
        """
        self.proba_distribution(beta_params)
        return self.get_actions(deterministic=deterministic)

    def log_prob_from_params(self, beta_params: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """
        :param beta_params: Output of the linear head, shape (batch, 2 * action_dim).
        :return: Sampled actions and their log-likelihood.
        """
        actions = self.actions_from_params(beta_params)
        return actions, self.log_prob(actions)


class BatchedCategoricalDistribution(Distribution):
    """
    ``n_elements`` independent categoricals of ``n_levels`` levels each (paper Sec. V.A, RIS phases).

    All elements are held as one (batch, M, C) tensor of log-probabilities (one
    ``log_softmax``), actions are looked up with one ``gather``, and sampling draws a
    single uniform per element and inverts the cumulative distribution with
    ``searchsorted``, which is exact and draws C times fewer random numbers than
    Gumbel-max or ``torch.multinomial``. Nothing loops over elements or levels.

    :param n_elements: Number of independent categoricals M (RIS elements).
    :param n_levels: Number of levels C of each categorical (phase levels).
    :param output_activation: ``None`` (default): the linear head gives the logits.
        ``"sigmoid"``: the head's output passes through a sigmoid before the softmax, as the
        paper's "Sigmoid output" (Sec. V.A) reads. The logits are then confined to (0, 1), so
        one level's probability can never exceed ``e / (e + C - 1)`` (about 5.3 % at C = 50):
        the policy cannot become confident about a phase. It is offered to reproduce the
        paper, not as the default.
    """

    def __init__(self, n_elements: int, n_levels: int, output_activation: str | None = None):
        super().__init__()
        if output_activation not in OUTPUT_ACTIVATIONS:
            raise ValueError(
                f"output_activation must be one of {OUTPUT_ACTIVATIONS}, got {output_activation!r}"
            )
        self.n_elements = n_elements
        self.n_levels = n_levels
        self.output_activation = output_activation
        self.log_probs: th.Tensor | None = None

    def proba_distribution_net(self, latent_dim: int) -> nn.Module:
        """
        Create the layer that outputs the flattened (M * C) logits.

        :param latent_dim: Dimension of the last layer of the policy network (before the action layer)
        :return: ``nn.Linear(latent_dim, n_elements * n_levels)``; element m owns the outputs
            ``m * C`` to ``(m + 1) * C - 1``.
        """
        return nn.Linear(latent_dim, self.n_elements * self.n_levels)

    def proba_distribution(
        self: SelfBatchedCategoricalDistribution, action_logits: th.Tensor
    ) -> SelfBatchedCategoricalDistribution:
        """
        Set the logits.

        :param action_logits: Flattened logits of shape (batch, M * C), or (batch, M, C).
        :return: self
        """
        logits = action_logits.reshape(-1, self.n_elements, self.n_levels)
        if self.output_activation == "sigmoid":
            logits = th.sigmoid(logits)
        self.log_probs = th.log_softmax(logits, dim=-1)
        return self

    @property
    def probs(self) -> th.Tensor:
        """:return: Probabilities of shape (batch, M, C)."""
        assert self.log_probs is not None, "call proba_distribution first"
        return self.log_probs.exp()

    def log_prob(self, actions: th.Tensor) -> th.Tensor:
        """
        Log-likelihood of the actions, summed over elements.

        :param actions: Level indices of shape (batch, M), integer or float.
        :return: Tensor of shape (batch,).
        """
        assert self.log_probs is not None, "call proba_distribution first"
        index = actions.reshape(-1, self.n_elements, 1).long()
        return self.log_probs.gather(-1, index).squeeze(-1).sum(dim=-1)

    def entropy(self) -> th.Tensor:
        """
        :return: Entropy summed over elements, shape (batch,).
        """
        assert self.log_probs is not None, "call proba_distribution first"
        return -(self.log_probs.exp() * self.log_probs).sum(dim=(-2, -1))

    def sample(self) -> th.Tensor:
        """
        :return: Level indices of shape (batch, M), dtype int64.
        """
        cdf = self.probs.cumsum(dim=-1)
        # Scaling by the last cdf entry absorbs float32 rounding in the cumulative sum.
        u = th.rand((*cdf.shape[:-1], 1), dtype=cdf.dtype, device=cdf.device) * cdf[..., -1:]
        return th.searchsorted(cdf, u, right=True).squeeze(-1).clamp_max(self.n_levels - 1)

    def mode(self) -> th.Tensor:
        """
        :return: The most likely level of every element, shape (batch, M), dtype int64.
        """
        assert self.log_probs is not None, "call proba_distribution first"
        return self.log_probs.argmax(dim=-1)

    def actions_from_params(self, action_logits: th.Tensor, deterministic: bool = False) -> th.Tensor:
        """
        :param action_logits: Flattened logits of shape (batch, M * C).
        :param deterministic: Return the mode instead of a sample.
        :return: Level indices of shape (batch, M).
        """
        self.proba_distribution(action_logits)
        return self.get_actions(deterministic=deterministic)

    def log_prob_from_params(self, action_logits: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """
        :param action_logits: Flattened logits of shape (batch, M * C).
        :return: Sampled actions and their log-likelihood.
        """
        actions = self.actions_from_params(action_logits)
        return actions, self.log_prob(actions)


class HybridDistribution(Distribution):
    """
    Product of Beta flight actions and batched categorical RIS phases (paper Sec. IV, V.A).

    One linear head (built by :meth:`proba_distribution_net`) outputs ``2 * flight_dim``
    Beta parameters followed by ``n_elements * n_levels`` logits; this is the paper's two
    output branches fused into one matrix product. Actions are one float tensor of shape
    (batch, flight_dim + n_elements): flight values in [0, 1] first, then the phase indices
    as floats. ``log_prob`` and ``entropy`` are the sums of the two parts, since the parts
    are independent given the state.

    :param flight_dim: Number of continuous flight actions (2 in the paper: yaw, distance; or the x, y step of ``flight="cartesian"``).
    :param n_elements: Number of RIS elements M.
    :param n_levels: Number of phase levels C.
    :param output_activation: ``None`` (default, plain logits) or ``"sigmoid"`` (the paper's
        "Sigmoid output", which caps each phase level's probability at about
        ``e / (e + C - 1)``); see :class:`BatchedCategoricalDistribution`. It applies to the
        RIS logits only: the Beta parameters always pass through ``1 + softplus``.
    :param epsilon: Margin keeping flight actions inside ``[epsilon, 1 - epsilon]``.
    """

    #: The action components, keys of the env's Dict action, in the order of :meth:`component_log_probs`.
    components = (FLIGHT_KEY, RIS_KEY)

    def __init__(
        self,
        flight_dim: int,
        n_elements: int,
        n_levels: int,
        output_activation: str | None = None,
        epsilon: float = 1e-6,
    ):
        super().__init__()
        self.flight_dim = flight_dim
        self.n_elements = n_elements
        self.n_levels = n_levels
        self.output_activation = output_activation
        self.flight_dist = BetaDistribution(flight_dim, epsilon=epsilon)
        self.ris_dist = BatchedCategoricalDistribution(
            n_elements, n_levels, output_activation=output_activation
        )

    @property
    def action_dim(self) -> int:
        """Width of the flat action tensor, ``flight_dim + n_elements``."""
        return self.flight_dim + self.n_elements

    @property
    def n_params(self) -> int:
        """Width of the head's output, ``2 * flight_dim + n_elements * n_levels``."""
        return 2 * self.flight_dim + self.n_elements * self.n_levels

    def proba_distribution_net(self, latent_dim: int) -> nn.Module:
        """
        Create the single output layer of both branches.

        :param latent_dim: Dimension of the last layer of the policy network (before the action layer)
        :return: ``nn.Linear(latent_dim, 2 * flight_dim + n_elements * n_levels)``.
        """
        return nn.Linear(latent_dim, self.n_params)

    def proba_distribution(self: SelfHybridDistribution, action_params: th.Tensor) -> SelfHybridDistribution:
        """
        :param action_params: Output of the head, shape (batch, 2 * flight_dim + n_elements * n_levels).
        :return: self
        """
        beta_params, logits = th.split(
            action_params, [2 * self.flight_dim, self.n_elements * self.n_levels], dim=-1
        )
        self.flight_dist.proba_distribution(beta_params)
        self.ris_dist.proba_distribution(logits)
        return self

    def split_actions(self, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """
        :param actions: Flat actions of shape (batch, flight_dim + n_elements).
        :return: Flight actions (batch, flight_dim) and phase indices (batch, n_elements), both float.
        """
        flight, ris = th.split(actions, [self.flight_dim, self.n_elements], dim=-1)
        return flight, ris

    def log_prob(self, actions: th.Tensor) -> th.Tensor:
        """
        :param actions: Flat actions of shape (batch, flight_dim + n_elements).
        :return: Joint log-likelihood, shape (batch,).
        """
        flight, ris = self.split_actions(actions)
        return self.flight_dist.log_prob(flight) + self.ris_dist.log_prob(ris)

    def component_log_probs(self, actions: th.Tensor) -> th.Tensor:
        """
        Log-likelihood of each action component, in the order of :attr:`components`.

        The two parts are independent given the state, so the rows sum to :meth:`log_prob`;
        factored credit assignment (:mod:`sb3_fed.credit`) weights each row by its own reward.

        :param actions: Flat actions of shape (batch, flight_dim + n_elements).
        :return: Tensor of shape (2, batch): the flight's log-likelihood, then the phases'.
        """
        flight, ris = self.split_actions(actions)
        return th.stack([self.flight_dist.log_prob(flight), self.ris_dist.log_prob(ris)])

    def entropy(self) -> th.Tensor:
        """
        :return: Joint entropy (differential for the flight part), shape (batch,).
        """
        return self.flight_dist.entropy() + self.ris_dist.entropy()

    def sample(self) -> th.Tensor:
        """
        :return: Flat actions of shape (batch, flight_dim + n_elements), float.
        """
        flight = self.flight_dist.sample()
        return th.cat([flight, self.ris_dist.sample().to(flight.dtype)], dim=-1)

    def mode(self) -> th.Tensor:
        """
        :return: Beta modes and per-element argmax levels, shape (batch, flight_dim + n_elements).
        """
        flight = self.flight_dist.mode()
        return th.cat([flight, self.ris_dist.mode().to(flight.dtype)], dim=-1)

    def actions_from_params(self, action_params: th.Tensor, deterministic: bool = False) -> th.Tensor:
        """
        :param action_params: Output of the head.
        :param deterministic: Return the mode instead of a sample.
        :return: Flat actions of shape (batch, flight_dim + n_elements).
        """
        self.proba_distribution(action_params)
        return self.get_actions(deterministic=deterministic)

    def log_prob_from_params(self, action_params: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """
        :param action_params: Output of the head.
        :return: Sampled flat actions and their joint log-likelihood.
        """
        actions = self.actions_from_params(action_params)
        return actions, self.log_prob(actions)


def check_hybrid_action_space(action_space: spaces.Space) -> None:
    """
    Raise a ``ValueError`` unless ``action_space`` is the hybrid flight/RIS action.

    The expected space is ``Dict({"flight": Box(0, 1, (d,)), "ris": MultiDiscrete([C] * M)})``
    with 1-D components, all levels equal and no ``start`` offset.

    :param action_space: The space to check.
    """
    expected = 'Dict({"flight": Box(0, 1, (d,)), "ris": MultiDiscrete([C] * M)})'
    if not isinstance(action_space, spaces.Dict) or set(action_space.spaces) != {FLIGHT_KEY, RIS_KEY}:
        raise ValueError(f"Expected the hybrid action space {expected}, got {action_space}")
    flight, ris = action_space[FLIGHT_KEY], action_space[RIS_KEY]
    if not isinstance(flight, spaces.Box) or len(flight.shape) != 1:
        raise ValueError(f"'flight' must be a 1-D Box(0, 1, (d,)) in {expected}, got {flight}")
    if not (np.all(flight.low == 0.0) and np.all(flight.high == 1.0)):
        raise ValueError(
            f"'flight' must have bounds [0, 1] (Beta support), got low={flight.low}, high={flight.high}"
        )
    if not isinstance(ris, spaces.MultiDiscrete) or ris.nvec.ndim != 1:
        raise ValueError(f"'ris' must be a 1-D MultiDiscrete([C] * M) in {expected}, got {ris}")
    if not np.all(ris.nvec == ris.nvec[0]) or np.any(ris.start != 0):
        raise ValueError(
            f"'ris' must have the same number of levels for every element and start 0, got {ris}"
        )


def is_hybrid_action_space(action_space: spaces.Space) -> bool:
    """
    :param action_space: The space to test.
    :return: Whether ``action_space`` is the hybrid flight/RIS Dict (see :func:`check_hybrid_action_space`).
    """
    try:
        check_hybrid_action_space(action_space)
    except ValueError:
        return False
    return True


def make_fed_distribution(action_space: spaces.Space, **dist_kwargs: Any) -> Distribution:
    """
    Return the distribution for ``action_space``, like SB3's ``make_proba_distribution``.

    The hybrid flight/RIS ``Dict`` gets a :class:`HybridDistribution`; Box (diagonal
    Gaussian), Discrete, MultiDiscrete and MultiBinary get SB3's standard distributions.

    :param action_space: The action space.
    :param dist_kwargs: Keyword arguments of the distribution's constructor
        (``output_activation``, ``epsilon`` for the hybrid one).
    :return: The distribution, not yet parametrised.
    """
    if isinstance(action_space, spaces.Dict):
        check_hybrid_action_space(action_space)
        return HybridDistribution(
            flight_dim=int(action_space[FLIGHT_KEY].shape[0]),
            n_elements=int(action_space[RIS_KEY].nvec.shape[0]),
            n_levels=int(action_space[RIS_KEY].nvec[0]),
            **dist_kwargs,
        )
    return make_proba_distribution(action_space, dist_kwargs=dist_kwargs or None)


def hybrid_to_env(actions: np.ndarray, flight_dim: int = 2) -> dict[str, np.ndarray]:
    """
    Convert flat hybrid actions into the env's dict action.

    :param actions: Array of shape (n, flight_dim + M), or (flight_dim + M,) for one action.
    :param flight_dim: Number of leading flight values.
    :return: ``{"flight": float32 (n, flight_dim), "ris": int64 (n, M)}``, without the
        leading axis when ``actions`` is 1-D.
    """
    actions = np.asarray(actions)
    flight = np.clip(actions[..., :flight_dim], 0.0, 1.0).astype(np.float32)
    ris = np.rint(actions[..., flight_dim:]).astype(np.int64)
    return {FLIGHT_KEY: flight, RIS_KEY: ris}


def env_to_hybrid(action: dict[str, np.ndarray]) -> np.ndarray:
    """
    Convert the env's dict action (batched or not) into the flat float32 representation.

    :param action: ``{"flight": (n, d) or (d,), "ris": (n, M) or (M,)}``.
    :return: Array of shape (n, d + M), or (d + M,) for an unbatched action.
    """
    flight = np.asarray(action[FLIGHT_KEY], dtype=np.float32)
    ris = np.asarray(action[RIS_KEY]).astype(np.float32)
    return np.concatenate([flight, ris], axis=-1)
