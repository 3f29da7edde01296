"""An SB3 ``ActorCriticPolicy`` with the hybrid Beta + batched-categorical head (paper Sec. V.A).

Stock SB3 algorithms only take a single ``Box``, ``Discrete`` or ``MultiDiscrete`` action.
:class:`sagin_envs.wrappers.FlattenHybridAction` turns the SAGIN env's hybrid Dict action
into ``Box(0, 1, (d + M,))``: the d flight values, then M phase values on the level grid
``v = c / (C - 1)``. With SB3's default policy that Box gets a diagonal Gaussian, which
ignores both the [0, 1] support of the flight action and the discreteness of the phases.

:class:`HybridActorCriticPolicy` keeps everything of SB3's ``ActorCriticPolicy`` (value
net, ``net_arch``, orthogonal init, save/load) and swaps the action distribution for
:class:`BoxHybridDistribution`: our :class:`~sb3_fed.distributions.HybridDistribution`
(Beta flight actions, one batched categorical over the (M, C) phase logits) speaking the
Box representation that SB3 stores in its rollout buffer. Samples and modes leave the
distribution as grid values ``c / (C - 1)``; actions coming back (``log_prob`` in
``evaluate_actions``) are mapped to ``c = floor(v (C - 1) + 1/2)``, the wrapper's own
rounding, which is exact on the grid. Log-likelihoods are therefore those of the discrete
phase indices (times the Beta density of the flight values), and PPO's ratios, A2C's
gradients and TRPO's KL are those of the hybrid policy.

Usage::

    import gymnasium as gym
    import sagin_envs
    from sagin_envs.wrappers import FlattenHybridAction
    from stable_baselines3 import PPO
    from sb3_fed.common import HybridActorCriticPolicy

    env = FlattenHybridAction(gym.make("SAGIN-Hotspot-v0"))
    model = PPO(HybridActorCriticPolicy, env, policy_kwargs=dict(phase_levels=env.phase_levels))

The Box does not carry C, so ``phase_levels`` must be given and must equal the wrapper's
(``env.get_wrapper_attr("phase_levels")`` reads it from a wrapped env).
"""

from __future__ import annotations

import copy
from functools import partial
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor
from stable_baselines3.common.type_aliases import Schedule
from torch import nn
from torch.distributions import Beta, kl_divergence, register_kl
from torch.distributions import Distribution as TorchDistribution

from sb3_fed.distributions import PHASE_VECTORS, HybridDistribution, check_phase_logits, tied_phase_logits

SelfBoxHybridDistribution = TypeVar("SelfBoxHybridDistribution", bound="BoxHybridDistribution")

#: keys of ``ActorCriticPolicy._get_constructor_parameters`` that configure the Gaussian head we replace
_GAUSSIAN_ONLY_PARAMETERS = ("log_std_init", "squash_output", "full_std", "use_expln")


class HybridTorchDistribution(TorchDistribution):
    """
    The hybrid product distribution as a ``torch.distributions.Distribution``, for KL divergences.

    SB3's :func:`~stable_baselines3.common.distributions.kl_divergence` (used by sb3-contrib's
    TRPO) calls ``torch.distributions.kl_divergence(p.distribution, q.distribution)``. This
    class is that ``.distribution``: it holds the Beta of the flight part and the (batch, M, C)
    log-probabilities of the phase part, and a KL rule registered with
    :func:`torch.distributions.register_kl` gives the sum of the parts' KLs (the parts are
    independent given the state). It is rebuilt on every parametrisation, so a shallow copy
    of the SB3 distribution keeps the old parameters, as TRPO expects.

    :param flight: Beta distribution of the flight actions, batch shape (batch, d).
    :param ris_log_probs: Phase log-probabilities, shape (batch, M, C).
    """

    arg_constraints: ClassVar[dict[str, Any]] = {}
    has_rsample = False

    def __init__(self, flight: Beta, ris_log_probs: th.Tensor):
        self.flight = flight
        self.ris_log_probs = ris_log_probs
        event_dim = flight.batch_shape[-1] + ris_log_probs.shape[-2]
        super().__init__(
            batch_shape=ris_log_probs.shape[:-2], event_shape=th.Size((event_dim,)), validate_args=False
        )

    def entropy(self) -> th.Tensor:
        """:return: Joint entropy (differential for the flight part), shape (batch,)."""
        ris_entropy = -(self.ris_log_probs.exp() * self.ris_log_probs).sum(dim=(-2, -1))
        return self.flight.entropy().sum(dim=-1) + ris_entropy


@register_kl(HybridTorchDistribution, HybridTorchDistribution)
def _kl_hybrid_hybrid(p: HybridTorchDistribution, q: HybridTorchDistribution) -> th.Tensor:
    flight_kl = kl_divergence(p.flight, q.flight).sum(dim=-1)
    ris_kl = (p.ris_log_probs.exp() * (p.ris_log_probs - q.ris_log_probs)).sum(dim=(-2, -1))
    return flight_kl + ris_kl


class BoxHybridDistribution(HybridDistribution):
    """
    :class:`~sb3_fed.distributions.HybridDistribution` in the Box representation of ``FlattenHybridAction``.

    Actions are float tensors of shape (batch, d + M): d flight values in [0, 1], then M
    phase values ``c / (C - 1)`` instead of the indices c. :meth:`sample` and :meth:`mode`
    return grid values; :meth:`log_prob` maps values to indices with
    ``c = floor(v (C - 1) + 1/2)`` clamped to [0, C - 1] (the wrapper's rounding after SB3's
    clipping to the Box), then evaluates the index log-likelihood. :attr:`distribution` is a
    :class:`HybridTorchDistribution`, so SB3's ``kl_divergence`` works (TRPO).

    :param flight_dim: Number of continuous flight actions d.
    :param n_elements: Number of RIS elements M.
    :param n_levels: Number of phase levels C (>= 2).
    :param output_activation: ``None`` or ``"sigmoid"``, see
        :class:`~sb3_fed.distributions.HybridDistribution`.
    :param epsilon: Margin keeping flight actions inside ``[epsilon, 1 - epsilon]``.
    """

    distribution: HybridTorchDistribution

    def proba_distribution(
        self: SelfBoxHybridDistribution, action_params: th.Tensor
    ) -> SelfBoxHybridDistribution:
        """
        :param action_params: Output of the head, shape (batch, 2 * flight_dim + n_elements * n_levels).
        :return: self
        """
        super().proba_distribution(action_params)
        assert self.ris_dist.log_probs is not None
        self.distribution = HybridTorchDistribution(self.flight_dist.distribution, self.ris_dist.log_probs)
        return self

    def phase_indices(self, values: th.Tensor) -> th.Tensor:
        """
        :param values: Phase values of shape (batch, M), on the grid ``c / (C - 1)`` or not.
        :return: Nearest phase indices ``floor(v (C - 1) + 1/2)`` in [0, C - 1], dtype int64.
            Exact on the grid; off the grid it is computed in float32, so a value within float32
            rounding of a half-way point between two levels may round the other way than the
            wrapper's float64 (only user-made actions are off the grid).
        """
        scaled = values * (self.n_levels - 1) + 0.5
        return scaled.floor().clamp(0, self.n_levels - 1).long()

    def phase_values(self, indices: th.Tensor) -> th.Tensor:
        """
        :param indices: Phase indices of shape (batch, M), integer or float.
        :return: Grid values ``c / (C - 1)``, float32 (bit-equal to ``sagin_envs.wrappers.phase_value``).
        """
        return indices.to(th.float32) / (self.n_levels - 1)

    def to_indices(self, actions: th.Tensor) -> th.Tensor:
        """
        :param actions: Box actions (batch, d + M).
        :return: The same actions in the index representation of :class:`HybridDistribution`.
        """
        flight, values = self.split_actions(actions)
        return th.cat([flight, self.phase_indices(values).to(flight.dtype)], dim=-1)

    def to_box(self, actions: th.Tensor) -> th.Tensor:
        """
        :param actions: Actions in the index representation (batch, d + M).
        :return: The same actions as Box actions (phase values on the grid).
        """
        flight, indices = self.split_actions(actions)
        return th.cat([flight, self.phase_values(indices).to(flight.dtype)], dim=-1)

    def log_prob(self, actions: th.Tensor) -> th.Tensor:
        """
        :param actions: Box actions (batch, d + M).
        :return: Joint log-likelihood of the flight values and the phase indices, shape (batch,).
        """
        flight, values = self.split_actions(actions)
        return self.flight_dist.log_prob(flight) + self.ris_dist.log_prob(self.phase_indices(values))

    def sample(self) -> th.Tensor:
        """:return: Box actions (batch, d + M) with phase values on the grid."""
        flight = self.flight_dist.sample()
        return th.cat([flight, self.phase_values(self.ris_dist.sample()).to(flight.dtype)], dim=-1)

    def mode(self) -> th.Tensor:
        """:return: Beta modes and the grid values of the most likely levels, (batch, d + M)."""
        flight = self.flight_dist.mode()
        return th.cat([flight, self.phase_values(self.ris_dist.mode()).to(flight.dtype)], dim=-1)

    def __copy__(self) -> BoxHybridDistribution:
        # The parts hold the parameters: copy them too, so that a copy taken before the next
        # ``proba_distribution`` (TRPO's ``old_distribution``) keeps evaluating the old policy.
        new = self.__class__.__new__(self.__class__)
        new.__dict__.update(self.__dict__)
        new.flight_dist = copy.copy(self.flight_dist)
        new.ris_dist = copy.copy(self.ris_dist)
        return new


def _check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_flat_hybrid_action_space(action_space: spaces.Space, flight_dim: int) -> int:
    """
    Raise a ``ValueError`` unless ``action_space`` is the Box of ``FlattenHybridAction``.

    :param action_space: The space to check: ``Box(0, 1, (flight_dim + M,))`` with M >= 1, float dtype.
    :param flight_dim: Number of leading flight values.
    :return: The number of RIS elements M.
    """
    expected = f"Box(0, 1, ({flight_dim} + M,)) with M >= 1 (FlattenHybridAction's action space)"
    if not isinstance(action_space, spaces.Box):
        raise ValueError(f"action_space must be {expected}, got {action_space}")
    if len(action_space.shape) != 1 or action_space.shape[0] < flight_dim + 1:
        raise ValueError(
            f"action_space must be {expected}: 1-D with at least {flight_dim + 1} values, "
            f"got shape {action_space.shape}"
        )
    if not np.issubdtype(action_space.dtype, np.floating):
        raise ValueError(f"action_space must be {expected} with a float dtype, got {action_space.dtype}")
    if not (np.all(action_space.low == 0.0) and np.all(action_space.high == 1.0)):
        raise ValueError(
            f"action_space must be {expected}: bounds [0, 1], got low={action_space.low}, "
            f"high={action_space.high}"
        )
    return int(action_space.shape[0]) - flight_dim


class HybridActorCriticPolicy(ActorCriticPolicy):
    """
    Actor-critic policy with Beta flight heads and batched categorical phase heads (paper Sec. V.A),
    for stock PPO, A2C and TRPO on ``FlattenHybridAction(gym.make("SAGIN-Hotspot-v0"))``.

    SB3's ``ActorCriticPolicy`` unchanged except for the action distribution: a
    :class:`BoxHybridDistribution` (one linear head with ``2 d + M C`` outputs) instead of
    the diagonal Gaussian that SB3 gives a Box. ``forward``, ``evaluate_actions``,
    ``get_distribution`` and ``_predict`` are SB3's; they see Box actions with phase values
    ``c / (C - 1)``, which the distribution maps to and from the indices c (see the module
    docstring). ``predict`` therefore returns Box actions on the wrapper's grid.
    No ``"MlpPolicy"``-style alias is registered: pass the class.

    :param observation_space: Observation space.
    :param action_space: ``Box(0, 1, (flight_dim + M,))``, the action space of ``FlattenHybridAction``.
    :param lr_schedule: Learning rate schedule (could be constant).
    :param net_arch: The policy and value networks, as in SB3: a list (both) or
        ``dict(pi=[...], vf=[...])``; default ``dict(pi=[64, 64], vf=[64, 64])``
        (the paper's actor is ``pi=[1024, 512, 256]``).
    :param activation_fn: Activation function.
    :param ortho_init: Whether to use orthogonal initialization (gain 0.01 for the action head, as SB3).
    :param use_sde: Must be False: gSDE perturbs a Gaussian head, which this policy does not have
        (the argument exists because on-policy algorithms always pass it).
    :param features_extractor_class: Features extractor to use.
    :param features_extractor_kwargs: Keyword arguments to pass to the features extractor.
    :param share_features_extractor: If True, the features extractor is shared between the policy
        and value networks.
    :param normalize_images: Whether to normalize images or not, dividing by 255.0 (True by default).
    :param optimizer_class: The optimizer to use, ``th.optim.Adam`` by default.
    :param optimizer_kwargs: Additional keyword arguments, excluding the learning rate, to pass to
        the optimizer.
    :param phase_levels: Number of phase levels C (an integer >= 2); required, since the Box
        does not carry it, and it must equal the wrapper's ``phase_levels``.
    :param flight_dim: Number of leading continuous flight values d (2 in the paper: yaw, distance).
    :param output_activation: ``None`` (default, plain logits) or ``"sigmoid"`` (the paper's
        "Sigmoid output", which caps each level's probability near ``e / (e + C - 1)``).
    :param phase_logits: Where the phase logits come from, as in
        :class:`~sb3_fed.fedpg.policies.FedPolicy`: ``"state"`` (default: the head's outputs, as in
        the paper), ``"constant"`` (beyond the paper: one learned vector ``phase_logits`` of M x C
        logits, the same in every state; the head then gives only the Beta parameters) or
        ``"tied"`` (beyond the paper: z[m, l] = c[l] + b[m, l], a row c shared by the elements,
        ``phase_shared_logits``, plus each element's offsets b; c's gradient sums all M elements').
        Both vectors start at 0 (uniform phases) and belong to the head's layer of the federation.
    :param phase_lr_scale: With a phase vector, its step size as a multiple of the policy's. SB3's
        algorithms set every parameter group's learning rate at each ``train()``, so the multiple
        is a reparametrisation: the stored vector is z / ``phase_lr_scale``. Adam and RMSprop
        (PPO's and A2C's optimizers) take steps that do not depend on the gradient's scale (up to
        their ``eps``), so z moves ``phase_lr_scale`` times as far per step, as FedPolicy's own
        parameter group does; with plain SGD it would be the square. Must be finite and > 0;
        other than 1 only with a vector.
    """

    action_dist: BoxHybridDistribution

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.Tanh,
        ortho_init: bool = True,
        use_sde: bool = False,
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        share_features_extractor: bool = True,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        phase_levels: int | None = None,
        flight_dim: int = 2,
        output_activation: str | None = None,
        phase_logits: str = "state",
        phase_lr_scale: float = 1.0,
    ):
        if phase_levels is None:
            raise ValueError(
                "phase_levels is required: the Box action of FlattenHybridAction does not carry the "
                "number of phase levels C; pass "
                "policy_kwargs=dict(phase_levels=env.get_wrapper_attr('phase_levels'))"
            )
        if use_sde:
            raise ValueError("use_sde=True is not supported: gSDE needs a Gaussian action head")
        # Set before ActorCriticPolicy.__init__, which calls our _build.
        self.phase_levels = _check_int("phase_levels", phase_levels, 2)
        self.flight_dim = _check_int("flight_dim", flight_dim, 1)
        self.n_elements = check_flat_hybrid_action_space(action_space, self.flight_dim)
        self.output_activation = output_activation
        check_phase_logits(phase_logits, phase_lr_scale)
        self.phase_logits_source = phase_logits
        self.phase_lr_scale = float(phase_lr_scale)
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=net_arch,
            activation_fn=activation_fn,
            ortho_init=ortho_init,
            use_sde=False,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            share_features_extractor=share_features_extractor,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        for key in _GAUSSIAN_ONLY_PARAMETERS:
            data.pop(key, None)
        data.update(
            dict(
                share_features_extractor=self.share_features_extractor,
                phase_levels=self.phase_levels,
                flight_dim=self.flight_dim,
                output_activation=self.output_activation,
                phase_logits=self.phase_logits_source,
                phase_lr_scale=self.phase_lr_scale,
            )
        )
        return data

    def _build(self, lr_schedule: Schedule) -> None:
        """
        Create the networks and the optimizer, as SB3's ``_build`` with the hybrid head.

        :param lr_schedule: Learning rate schedule; ``lr_schedule(1)`` is the initial learning rate.
        """
        self.action_dist = BoxHybridDistribution(
            self.flight_dim, self.n_elements, self.phase_levels, output_activation=self.output_activation
        )
        self._build_mlp_extractor()
        latent_dim = self.mlp_extractor.latent_dim_pi
        self.phase_logits: nn.Parameter | None = None
        self.phase_shared_logits: nn.Parameter | None = None
        if self.phase_logits_source in PHASE_VECTORS:
            # the head gives the Betas only; the phases are one vector, like a Gaussian's log_std
            self.action_net = nn.Linear(latent_dim, 2 * self.flight_dim)
            self.phase_logits = nn.Parameter(th.zeros(self.n_elements * self.phase_levels))
            if self.phase_logits_source == "tied":
                self.phase_shared_logits = nn.Parameter(th.zeros(self.phase_levels))
        else:
            self.action_net = self.action_dist.proba_distribution_net(latent_dim=latent_dim)
        self.value_net = nn.Linear(self.mlp_extractor.latent_dim_vf, 1)

        if self.ortho_init:
            # A dict, in a fixed order (the init draws random numbers); one extractor when shared.
            module_gains: dict[nn.Module, float] = {
                self.pi_features_extractor: np.sqrt(2),
                self.vf_features_extractor: np.sqrt(2),
            }
            module_gains.update({self.mlp_extractor: np.sqrt(2), self.action_net: 0.01, self.value_net: 1.0})
            for module, gain in module_gains.items():
                module.apply(partial(self.init_weights, gain=gain))

        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)  # type: ignore[call-arg]

    def _get_action_dist_from_latent(self, latent_pi: th.Tensor) -> BoxHybridDistribution:
        """
        :param latent_pi: Latent code of the actor.
        :return: The action distribution, parametrised.
        """
        params = self.action_net(latent_pi)
        vector = self.phase_vector_logits()
        if vector is not None:
            params = th.cat([params, vector.expand(*params.shape[:-1], -1)], dim=-1)
        return self.action_dist.proba_distribution(params)

    def phase_vector_logits(self) -> th.Tensor | None:
        """
        The state-independent phase logits z (M x C, element by element), or None when the head
        gives them (``phase_logits="state"``): ``phase_lr_scale`` times the stored vector, with
        ``"tied"`` z[m, l] = s (c[l] + b[m, l]).

        :return: Shape (M * C,), differentiable, or None.
        """
        if self.phase_logits is None:
            return None
        vector = tied_phase_logits(self.phase_logits, self.phase_shared_logits, self.n_elements)
        return vector * self.phase_lr_scale if self.phase_lr_scale != 1.0 else vector


__all__ = [
    "BoxHybridDistribution",
    "HybridActorCriticPolicy",
    "HybridTorchDistribution",
    "check_flat_hybrid_action_space",
]
