"""Policies for FedPG: an actor-only MLP with a layer partition for personalisation.

Paper Sec. V.A: three hidden layers of 1024, 512 and 256 Tanh units; two Beta
distributions for the UAV flight control and M = 120 categoricals of C = 50 levels for
the RIS phases. Alg. 1 and Sec. IV.C: the network is split into layers z = 0..Z-1, and
node n keeps its own parameters for z < e_n and takes the global ones otherwise;
:meth:`FedPolicy.layer_groups` gives that split.
"""

from __future__ import annotations

from collections.abc import ItemsView, KeysView, Mapping, Sequence, ValuesView
from functools import partial
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import (
    BernoulliDistribution,
    CategoricalDistribution,
    DiagGaussianDistribution,
    Distribution,
    MultiCategoricalDistribution,
)
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from sb3_fed.common.step_sizes import LR_SCALE
from sb3_fed.distributions import (
    PHASE_LOGITS,
    PHASE_PARAMETERS,
    PHASE_VECTORS,
    HybridDistribution,
    check_hybrid_action_space,
    check_phase_logits,
    hybrid_to_env,
    make_fed_distribution,
    tied_phase_logits,
)

#: the paper's hidden layers (Sec. V.A), FedPolicy's default ``net_arch`` (also for ``net_arch=None``)
DEFAULT_NET_ARCH = (1024, 512, 256)


class HybridActionBatch(list):
    """
    A batch of n hybrid actions, in both conventions at once.

    SB3's ``VecEnv`` (``DummyVecEnv.step_wait`` calls ``envs[i].step(actions[i])``,
    ``SubprocVecEnv`` iterates) needs one action per env, while a Gymnasium ``VectorEnv`` of
    the Dict space (``SAGINVectorEnv``, ``SyncVectorEnv``) needs one dict of batched arrays.
    This is the list of the n per-env dicts ``{"flight": (d,), "ris": (M,)}`` (``len``,
    ``[i]``, iteration and slicing are the list's), and a string key gives the batched array
    instead: ``batch["flight"]`` (n, d) float32, ``batch["ris"]`` (n, M) int64, with
    ``keys()``, ``values()`` and ``items()`` as a dict's. The per-env dicts hold views of the
    batched arrays.

    :param arrays: The batched env action ``{"flight": (n, d), "ris": (n, M)}``.
    """

    def __init__(self, arrays: Mapping[str, np.ndarray]):
        self.arrays = dict(arrays)
        n_actions = len(next(iter(self.arrays.values())))
        super().__init__({key: value[i] for key, value in self.arrays.items()} for i in range(n_actions))

    def __getitem__(self, index: Any) -> Any:  # type: ignore[override]
        if isinstance(index, str):
            return self.arrays[index]
        return super().__getitem__(index)

    def __contains__(self, item: object) -> bool:
        if isinstance(item, str):
            return item in self.arrays
        return super().__contains__(item)

    def keys(self) -> KeysView[str]:
        """:return: The action keys, as the dict of batched arrays."""
        return self.arrays.keys()

    def values(self) -> ValuesView[np.ndarray]:
        """:return: The batched arrays."""
        return self.arrays.values()

    def items(self) -> ItemsView[str, np.ndarray]:
        """:return: ``(key, batched array)`` pairs."""
        return self.arrays.items()


def _check_net_arch(net_arch: Any) -> list[int]:
    """``net_arch`` as a list of positive ints; ``None`` is the default (as in SB3)."""
    if net_arch is None:
        return list(DEFAULT_NET_ARCH)
    if isinstance(net_arch, Mapping):
        raise ValueError(
            "net_arch: FedPolicy is actor-only (no value network), so it takes one list of hidden "
            f"layer sizes, e.g. net_arch={list(net_arch.get('pi', DEFAULT_NET_ARCH))}; got {dict(net_arch)!r}"
        )
    if isinstance(net_arch, str | bytes) or not isinstance(net_arch, Sequence):
        raise ValueError(f"net_arch must be None or a list of positive integers, got {net_arch!r}")
    for units in net_arch:
        if isinstance(units, bool) or not isinstance(units, int | np.integer) or units < 1:
            raise ValueError(f"net_arch must be None or a list of positive integers, got {net_arch!r}")
    return [int(units) for units in net_arch]


class FedPolicy(BasePolicy):
    """
    Actor-only policy for policy-gradient methods (FedPG, SVRPG, GPOMDP): no value function.

    An MLP (paper Sec. V.A: 1024-512-256, Tanh) maps the features to the parameters of the
    action distribution. The hybrid action ``Dict({"flight": Box(0, 1, (d,)),
    "ris": MultiDiscrete([C] * M)})`` uses :class:`~sb3_fed.distributions.HybridDistribution`
    (Beta flight actions, batched categorical phases); Box, Discrete, MultiDiscrete and
    MultiBinary actions use SB3's standard distributions (diagonal Gaussian for Box).

    Internally the hybrid action is one float tensor (batch, d + M); :meth:`predict`
    returns the env's dict action instead (a :class:`HybridActionBatch` for a batch).

    For personalisation (paper Alg. 1) the parameters are partitioned into
    ``Z = len(net_arch) + 1`` layers, see :meth:`layer_groups`.

    :param observation_space: Observation space.
    :param action_space: Action space.
    :param lr_schedule: Learning rate schedule; ``lr_schedule(1)`` is the optimizer's learning rate.
    :param net_arch: Units of each hidden layer (paper Sec. V.A: 1024, 512, 256, the default,
        also for ``None``); ``[]`` maps the features straight to the head (then Z = 1).
    :param activation_fn: Activation after each hidden layer (paper: Tanh).
    :param output_activation: ``None`` (default) or ``"sigmoid"``: the paper's "Sigmoid output"
        applied to the RIS logits, which caps each phase level's probability near
        ``e / (e + C - 1)``. Only valid for the hybrid action.
    :param ortho_init: Orthogonal initialisation as in SB3 (gain sqrt(2) for the hidden
        layers and the features extractor, ``head_gain`` for the output head, zero biases).
    :param head_gain: Gain of the output head's orthogonal initialisation (SB3's 0.01, the
        default): the scale of the initial logits, hence how far from uniform the first phase
        and flight distributions start. The paper does not give it. Must be > 0; used only with
        ``ortho_init``.
    :param phase_logits: Where the RIS phase logits come from (hybrid action only): ``"state"``
        (default, the paper's network): rows of the output head, functions of the state;
        ``"constant"`` (beyond the paper): one learned vector ``phase_logits`` of M x C logits that
        does not read the state, as SB3's state-independent ``log_std`` of a Gaussian. The head then
        gives the flight's Beta parameters only, so the hidden layers learn the flight alone and the
        phases cannot saturate them. With the paper's all-ones line of sight one phase vector is
        optimal in every state; under ``los="upa"`` the best phases depend on the geometry, which a
        constant vector cannot follow. It starts at 0 (uniform phases) and belongs to the head's
        layer of the partition (:meth:`layer_groups`).
        ``"tied"`` (beyond the paper): the same vector, written z[m, l] = c[l] + b[m, l] with one
        row ``phase_shared_logits`` c of C logits shared by the M elements and each element's
        offsets ``phase_logits`` b (both start at 0). The gradient of c sums the M elements'
        gradients, so c learns from the whole array's gain, where each b[m] learns from its
        element's 1/M share of it. With the all-ones line of sight, equal phases are optimal and c
        finds them; b lets an element depart from the shared row.
    :param phase_lr_scale: The step size of the constant phase logits, as a multiple of the
        schedule's (an optimizer group with ``lr_scale``, :mod:`sb3_fed.common.step_sizes`): one
        vector gets one gradient entry per slot of the batch, summed, while Adam's step does not
        grow with it, so at the network's step size it barely moves in the paper's budget. Must be
        finite and > 0; other than 1 only with ``phase_logits="constant"`` or ``"tied"`` (both of
        whose vectors take it).
    :param element_lr_scale: With ``phase_logits="tied"``, the step size of the element offsets b
        as a multiple of the phase step (the shared row c keeps the phase step; beyond the paper).
        Adam normalises every parameter's step, so each b[m], which learns from its element's 1/M
        share of the array gain, moves as fast as c, which learns from all M: the offsets wander
        and a few elements leave the shared level where equal phases are optimal. A multiple below
        1 keeps b small beside c. Must be finite and > 0; other than 1 only with ``"tied"``. With
        1 (default) c and b share one optimizer group, as before this option.
    :param features_extractor_class: Features extractor to use.
    :param features_extractor_kwargs: Keyword arguments to pass to the features extractor.
    :param normalize_images: Whether to normalize images or not, dividing by 255.0 (True by default).
    :param optimizer_class: The optimizer to use, ``th.optim.Adam`` by default.
    :param optimizer_kwargs: Additional keyword arguments, excluding the learning rate, to pass
        to the optimizer; as in SB3's ``ActorCriticPolicy``, Adam gets ``eps=1e-5`` when None.
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        net_arch: Sequence[int] | None = DEFAULT_NET_ARCH,
        activation_fn: type[nn.Module] = nn.Tanh,
        output_activation: str | None = None,
        ortho_init: bool = True,
        head_gain: float = 0.01,
        phase_logits: str = "state",
        phase_lr_scale: float = 1.0,
        element_lr_scale: float = 1.0,
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ):
        check_phase_logits(phase_logits, phase_lr_scale)
        if (
            isinstance(element_lr_scale, bool)
            or not isinstance(element_lr_scale, int | float)
            or not 0 < element_lr_scale < np.inf
        ):
            raise ValueError(f"element_lr_scale must be a finite number > 0, got {element_lr_scale!r}")
        if element_lr_scale != 1 and phase_logits != "tied":
            raise ValueError(
                f"element_lr_scale={element_lr_scale!r} needs phase_logits='tied' (the element offsets "
                f"of the tied phase vector), got phase_logits={phase_logits!r}"
            )
        if (
            isinstance(head_gain, bool)
            or not isinstance(head_gain, int | float)
            or not 0 < head_gain < np.inf
        ):
            raise ValueError(f"head_gain must be a finite number > 0, got {head_gain!r}")
        if optimizer_kwargs is None:
            optimizer_kwargs = {}
            # Same default as SB3's ActorCriticPolicy, so PPO and FedPG runs compare like for like.
            if optimizer_class == th.optim.Adam:
                optimizer_kwargs["eps"] = 1e-5

        super().__init__(
            observation_space,
            action_space,
            features_extractor_class,
            features_extractor_kwargs,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            normalize_images=normalize_images,
        )

        self.is_hybrid = isinstance(action_space, spaces.Dict)
        if output_activation is not None and not self.is_hybrid:
            raise ValueError(
                f"output_activation={output_activation!r} applies to the hybrid Dict action's RIS logits "
                f"only; got action space {action_space}"
            )
        if phase_logits != "state" and not self.is_hybrid:
            raise ValueError(
                f"phase_logits={phase_logits!r} applies to the hybrid Dict action's RIS logits only; "
                f"got action space {action_space}"
            )
        self.phase_logits_source = phase_logits
        self.phase_lr_scale = float(phase_lr_scale)
        self.element_lr_scale = float(element_lr_scale)
        self.net_arch = _check_net_arch(net_arch)
        self.activation_fn = activation_fn
        self.output_activation = output_activation
        self.ortho_init = ortho_init
        self.head_gain = float(head_gain)

        self.features_extractor = self.make_features_extractor()
        self.features_dim = self.features_extractor.features_dim

        dist_kwargs = {"output_activation": output_activation} if self.is_hybrid else {}
        self.action_dist = make_fed_distribution(action_space, **dist_kwargs)

        self._build(lr_schedule)

    def _build(self, lr_schedule: Schedule) -> None:
        """
        Create the hidden layers, the output head and the optimizer.

        :param lr_schedule: Learning rate schedule; ``lr_schedule(1)`` is the initial learning rate.
        """
        layers: list[nn.Module] = []
        in_dim = self.features_dim
        for units in self.net_arch:
            layers += [nn.Linear(in_dim, units), self.activation_fn()]
            in_dim = units
        self.policy_net = nn.Sequential(*layers)
        self.latent_dim_pi = in_dim

        self.log_std: nn.Parameter | None = None
        self.phase_logits: nn.Parameter | None = None
        self.phase_shared_logits: nn.Parameter | None = None
        if isinstance(self.action_dist, DiagGaussianDistribution):
            self.action_net, self.log_std = self.action_dist.proba_distribution_net(latent_dim=in_dim)
        elif isinstance(self.action_dist, HybridDistribution) and self.phase_logits_source in PHASE_VECTORS:
            # the head gives the Betas only; the phases are one vector, like log_std
            self.action_net = nn.Linear(in_dim, 2 * self.action_dist.flight_dim)
            self.phase_logits = nn.Parameter(
                th.zeros(self.action_dist.n_elements * self.action_dist.n_levels), requires_grad=True
            )
            if self.phase_logits_source == "tied":
                self.phase_shared_logits = nn.Parameter(
                    th.zeros(self.action_dist.n_levels), requires_grad=True
                )
        elif isinstance(
            self.action_dist,
            HybridDistribution
            | CategoricalDistribution
            | MultiCategoricalDistribution
            | BernoulliDistribution,
        ):
            self.action_net = self.action_dist.proba_distribution_net(latent_dim=in_dim)
        else:
            raise NotImplementedError(f"Unsupported distribution '{self.action_dist}'.")

        if self.ortho_init:
            module_gains = {
                self.features_extractor: np.sqrt(2),
                self.policy_net: np.sqrt(2),
                self.action_net: self.head_gain,
            }
            for module, gain in module_gains.items():
                module.apply(partial(self.init_weights, gain=gain))

        rate = lr_schedule(1)
        groups: Any = self.parameters()
        if self.phase_logits is not None:
            others = [p for name, p in self.named_parameters() if name not in PHASE_PARAMETERS]
            phases = [p for name, p in self.named_parameters() if name in PHASE_PARAMETERS]
            if self.element_lr_scale != 1.0:
                phases = [p for p in phases if p is not self.phase_logits]
            groups = [
                {"params": others, "lr": rate, LR_SCALE: 1.0},
                {
                    "params": phases,
                    "lr": rate * self.phase_lr_scale,
                    LR_SCALE: self.phase_lr_scale,
                },
            ]
            if self.element_lr_scale != 1.0:
                # a third group, so that a model saved without the option keeps its two
                scale = self.phase_lr_scale * self.element_lr_scale
                groups.append({"params": [self.phase_logits], "lr": rate * scale, LR_SCALE: scale})
        self.optimizer = self.optimizer_class(groups, lr=rate, **self.optimizer_kwargs)  # type: ignore[call-arg]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            dict(
                lr_schedule=self._dummy_schedule,  # not needed to load the policy alone
                net_arch=self.net_arch,
                activation_fn=self.activation_fn,
                output_activation=self.output_activation,
                ortho_init=self.ortho_init,
                head_gain=self.head_gain,
                phase_logits=self.phase_logits_source,
                phase_lr_scale=self.phase_lr_scale,
                element_lr_scale=self.element_lr_scale,
                features_extractor_class=self.features_extractor_class,
                features_extractor_kwargs=self.features_extractor_kwargs,
                optimizer_class=self.optimizer_class,
                optimizer_kwargs=self.optimizer_kwargs,
            )
        )
        return data

    # --- distribution -------------------------------------------------------------------

    def phase_vector_logits(self) -> th.Tensor | None:
        """
        The state-independent phase logits z (M x C, element by element), or None when the head
        gives them (``phase_logits="state"``): ``phase_logits`` itself, or with ``"tied"``
        z[m, l] = c[l] + b[m, l] (the shared row ``phase_shared_logits`` plus the offsets ``phase_logits``).

        :return: Shape (M * C,), differentiable, or None.
        """
        if self.phase_logits is None:
            return None
        return tied_phase_logits(self.phase_logits, self.phase_shared_logits, self.action_dist.n_elements)

    def _get_action_dist_from_latent(self, latent_pi: th.Tensor) -> Distribution:
        """
        :param latent_pi: Output of the last hidden layer.
        :return: The action distribution, parametrised.
        """
        params = self.action_net(latent_pi)
        phases = self.phase_vector_logits()
        if phases is not None:
            params = th.cat([params, phases.expand(*params.shape[:-1], -1)], dim=-1)
        if isinstance(self.action_dist, DiagGaussianDistribution):
            return self.action_dist.proba_distribution(params, self.log_std)
        return self.action_dist.proba_distribution(params)

    def get_distribution(self, obs: PyTorchObs) -> Distribution:
        """
        :param obs: Observations (batch first).
        :return: The action distribution for ``obs``.
        """
        features = self.extract_features(obs, self.features_extractor)
        return self._get_action_dist_from_latent(self.policy_net(features))

    def _prepare_actions(self, actions: th.Tensor) -> th.Tensor:
        # Rollout buffers store Discrete actions as (batch, 1) floats; Categorical wants (batch,) ints.
        if isinstance(self.action_dist, CategoricalDistribution):
            return actions.long().flatten()
        return actions

    def forward(self, obs: th.Tensor, deterministic: bool = False) -> tuple[th.Tensor, th.Tensor]:
        """
        Sample actions and their log-likelihood.

        :param obs: Observations (batch first).
        :param deterministic: Whether to use the distribution's mode instead of sampling.
        :return: Actions, shape (batch, *action_space.shape) or (batch, d + M) for the hybrid
            action, and their log-likelihood, shape (batch,).
        """
        distribution = self.get_distribution(obs)
        actions = distribution.get_actions(deterministic=deterministic)
        log_prob = distribution.log_prob(actions)
        if not self.is_hybrid:
            actions = actions.reshape((-1, *self.action_space.shape))  # type: ignore[misc]
        return actions, log_prob

    def log_prob(self, obs: PyTorchObs, actions: th.Tensor) -> th.Tensor:
        """
        Log-likelihood log pi(a | s) of the given actions (the term of the GPOMDP estimator, paper Sec. IV.A).

        :param obs: Observations (batch first).
        :param actions: Actions as returned by :meth:`forward` (flat float tensor for the hybrid action).
        :return: Tensor of shape (batch,).
        """
        return self.get_distribution(obs).log_prob(self._prepare_actions(actions))

    def component_log_probs(self, obs: PyTorchObs, actions: th.Tensor) -> th.Tensor:
        """
        Log-likelihood of each action component, for factored credit assignment (:mod:`sb3_fed.credit`).

        :param obs: Observations (batch first).
        :param actions: Actions as returned by :meth:`forward`.
        :return: Shape (K, batch), rows summing to :meth:`log_prob`: for the hybrid action
            K = 2 in the order of ``HybridDistribution.components`` (flight, then phases);
            for any other action K = 1, the total log-likelihood.
        """
        distribution = self.get_distribution(obs)
        if isinstance(distribution, HybridDistribution):
            return distribution.component_log_probs(actions)
        return distribution.log_prob(self._prepare_actions(actions)).unsqueeze(0)

    def entropy(self, obs: PyTorchObs) -> th.Tensor:
        """
        :param obs: Observations (batch first).
        :return: Entropy of the action distribution, shape (batch,).
        """
        entropy = self.get_distribution(obs).entropy()
        assert entropy is not None
        return entropy

    def evaluate_actions(self, obs: PyTorchObs, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """
        Log-likelihood and entropy in one forward pass (SB3's ``evaluate_actions`` without values).

        :param obs: Observations (batch first).
        :param actions: Actions as returned by :meth:`forward`.
        :return: Log-likelihood and entropy, each of shape (batch,).
        """
        distribution = self.get_distribution(obs)
        entropy = distribution.entropy()
        assert entropy is not None
        return distribution.log_prob(self._prepare_actions(actions)), entropy

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        """
        :param observation: Observations as a tensor (batch first).
        :param deterministic: Whether to use the distribution's mode instead of sampling.
        :return: Actions (flat float tensor for the hybrid action).
        """
        return self.get_distribution(observation).get_actions(deterministic=deterministic)

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray | dict[str, np.ndarray] | HybridActionBatch, tuple[np.ndarray, ...] | None]:
        """
        Get the policy action from an observation, as SB3's ``BasePolicy.predict``.

        For the hybrid action the result is the env's dict action: for a single observation
        ``{"flight": float32 (d,), "ris": int64 (M,)}``; for a batch of n a
        :class:`HybridActionBatch`, the list of the n per-env dicts that SB3's ``VecEnv`` steps
        (so ``evaluate_policy`` and ``EvalCallback`` work), whose ``["flight"]`` (n, d) and
        ``["ris"]`` (n, M) are the batched arrays a Gymnasium ``VectorEnv`` steps. Other
        spaces behave exactly as in SB3 (Box actions clipped to bounds).

        :param observation: The input observation (single or batched).
        :param state: The last hidden states (unused, no recurrence; returned unchanged).
        :param episode_start: The last masks (unused, no recurrence).
        :param deterministic: Whether or not to return deterministic actions.
        :return: The action and the (unchanged) state.
        """
        if not self.is_hybrid:
            return super().predict(observation, state, episode_start, deterministic)

        self.set_training_mode(False)
        if isinstance(observation, tuple) and len(observation) == 2 and isinstance(observation[1], dict):
            raise ValueError(
                "You have passed a tuple (obs, info) to predict() instead of an observation: "
                "use `obs, info = env.reset()` and pass `obs`."
            )
        obs_tensor, vectorized_env = self.obs_to_tensor(observation)
        with th.no_grad():
            actions = self._predict(obs_tensor, deterministic=deterministic)
        assert isinstance(self.action_dist, HybridDistribution)
        env_actions = hybrid_to_env(actions.cpu().numpy(), flight_dim=self.action_dist.flight_dim)
        if not vectorized_env:
            return {key: value[0] for key, value in env_actions.items()}, state
        return HybridActionBatch(env_actions), state

    # --- layer partition (paper Alg. 1) ---------------------------------------------------

    @property
    def n_layers(self) -> int:
        """Number Z of layers of the partition: the hidden layers, then the output head(s)."""
        return len(self.net_arch) + 1

    def layer_groups(self) -> list[list[str]]:
        """
        Partition of the parameter names into the paper's layers z = 0..Z-1 (Alg. 1).

        Group z < Z - 1 holds hidden layer z (its Linear weight and bias, and any parameters of
        the modules that follow it before the next Linear); group 0 also holds the features
        extractor's parameters. Group Z - 1 holds every output head (``action_net`` and, for
        Box actions, ``log_std``; the phase vector's ``phase_logits`` and ``phase_shared_logits``), so the heads always move together. Every parameter of
        ``named_parameters()`` is in exactly one group, in ``named_parameters()`` order.

        :return: ``Z`` lists of parameter names.
        """
        layer_of_module: dict[str, int] = {"features_extractor": 0, "action_net": self.n_layers - 1}
        z = -1
        for index, module in enumerate(self.policy_net):
            if isinstance(module, nn.Linear):
                z += 1
            layer_of_module[f"policy_net.{index}"] = max(z, 0)

        groups: list[list[str]] = [[] for _ in range(self.n_layers)]
        for name, _ in self.named_parameters():
            if name == "log_std" or name in PHASE_PARAMETERS:
                groups[-1].append(name)
                continue
            prefix = name.rsplit(".", 1)[0]
            while prefix and prefix not in layer_of_module:
                prefix = prefix.rsplit(".", 1)[0] if "." in prefix else ""
            if not prefix:
                raise RuntimeError(f"Parameter {name!r} belongs to no layer of the partition")
            groups[layer_of_module[prefix]].append(name)
        return groups

    def layer_parameters(self) -> list[list[nn.Parameter]]:
        """
        :return: The parameters of each layer z = 0..Z-1, in the order of :meth:`layer_groups`.
        """
        params = dict(self.named_parameters())
        return [[params[name] for name in group] for group in self.layer_groups()]


class HybridMlpPolicy(FedPolicy):
    """
    :class:`FedPolicy` restricted to the hybrid flight/RIS action of ``SAGIN-Hotspot-v0``
    (paper Sec. V.A): ``Dict({"flight": Box(0, 1, (2,)), "ris": MultiDiscrete([C] * M)})``.

    Raises ``ValueError`` for any other action space, so a mis-configured env fails at
    construction rather than silently getting a Gaussian policy. Parameters as :class:`FedPolicy`.

    :param observation_space: Observation space.
    :param action_space: The hybrid Dict action space.
    :param lr_schedule: Learning rate schedule.
    :param kwargs: Further keyword arguments of :class:`FedPolicy`.
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        **kwargs: Any,
    ):
        try:
            check_hybrid_action_space(action_space)
        except ValueError as error:
            raise ValueError(f"HybridMlpPolicy needs the hybrid action space: {error}") from None
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)


MlpPolicy = FedPolicy

policy_aliases: dict[str, type[BasePolicy]] = {
    "MlpPolicy": MlpPolicy,
    "HybridMlpPolicy": HybridMlpPolicy,
}

__all__ = [
    "DEFAULT_NET_ARCH",
    "PHASE_LOGITS",
    "PHASE_PARAMETERS",
    "PHASE_VECTORS",
    "FedPolicy",
    "HybridActionBatch",
    "HybridMlpPolicy",
    "MlpPolicy",
    "policy_aliases",
]
