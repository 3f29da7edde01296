"""N node policies as one stacked MLP: one batched forward, one manual backward (paper Alg. 1, line 11).

FedPG's N nodes run policies of the same architecture with different parameters theta^R_n.
Their local GPOMDP gradients (Eq. (localG)) are the gradients of N independent surrogate losses,
each a function of the output of that node's network on that node's traces. This module stacks
the N networks' layers into (N, out, in) tensors, so that

- the forward over (N, n, obs_dim) rows writes every layer's activations into preallocated
  buffers (the sampling pass of :mod:`sb3_fed.node_sampling` writes them while it samples, so the
  gradient needs no second forward). Each node's rows go through the very ``addmm`` call that the
  policy's own ``nn.Linear`` makes, so a node gets the same floats stacked, alone, or in its own
  policy's forward (a batched ``baddbmm`` may round differently with the batch size);
- the backward is written out by hand: autograd only differentiates the cheap part, the loss as
  a function of the head outputs (log-softmax, Beta, Gaussian log-likelihoods), and each layer's
  weight and input gradients are two ``torch.bmm`` over all n rows of all N nodes.

The gradient of each node is returned as one flat vector in the order of ``policy.parameters()``
(the order :func:`~sb3_fed.estimators.flat_grad` uses), so it drops into the code that used the
autograd path. Parameters of the distribution that are not part of the MLP (the diagonal
Gaussian's ``log_std``) are differentiated by autograd together with the loss. State-independent
head outputs (the constant ``phase_logits`` of ``FedPolicy(phase_logits="constant")``) are
written after the Linear head's outputs in every row, and their gradient is the head
gradient's sum over the rows. A row tied to them (``phase_shared_logits`` of
``phase_logits="tied"``, added to every element's logits) gets the sum of that gradient over the
elements.

The fast path applies to :class:`~sb3_fed.fedpg.policies.FedPolicy` with the default
``FlattenExtractor``, a ``policy_net`` of ``Linear`` layers each followed by Tanh, ReLU,
LeakyReLU, Sigmoid or Identity (activations whose derivative is a function of their output),
and one ``Linear`` head; :meth:`StackedMLP.supports` says whether a policy qualifies.

Floating point: in float32 the gradients equal autograd's up to the order of the sums (the weight
gradients sum the rows step-major over a padded grid, autograd over the valid steps in trace
order), about 1e-7 of the gradient's scale; runs continue along a slightly different path than
with the autograd code. ``precision="bf16"`` keeps weights
and activations in bfloat16 for the matrix products (head outputs, log-probabilities and gradients
in float32); it is approximate and pays only on CPUs with native bfloat16 arithmetic (AVX-512 BF16
or AMX) or on GPUs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import (
    BernoulliDistribution,
    CategoricalDistribution,
    DiagGaussianDistribution,
    Distribution,
    MultiCategoricalDistribution,
)
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.torch_layers import FlattenExtractor
from torch import nn

from sb3_fed.distributions import HybridDistribution, make_fed_distribution
from sb3_fed.estimators import (
    IW_MODES,
    gpomdp_surrogate,
    importance_log_weights,
    importance_weights,
)
from sb3_fed.rollout import TraceBatch

PRECISIONS = ("fp32", "bf16")
SUPPORTED_ACTIVATIONS = (nn.Tanh, nn.ReLU, nn.LeakyReLU, nn.Sigmoid, nn.Identity)
SUPPORTED_DISTRIBUTIONS = (
    HybridDistribution,
    CategoricalDistribution,
    MultiCategoricalDistribution,
    BernoulliDistribution,
    DiagGaussianDistribution,
)
# Distribution parameters that live outside the MLP and are differentiated by autograd.
EXTRA_PARAMETERS = ("log_std",)
# State-independent head outputs, appended to the Linear head's outputs of every row.
HEAD_CONSTANTS = ("phase_logits",)
# Rows added to every block of a head constant: (row, constant it is tied to).
TIED_ROWS = {"phase_shared_logits": "phase_logits"}

#: ``loss_fn(head_out, extra_params) -> losses``: head outputs (N, n, P), the stacked extra
#: parameters by name (each (N, *shape)), the loss of every node (N,).
LossFn = Callable[[th.Tensor, dict[str, th.Tensor]], th.Tensor]


@dataclass
class StackedActivations:
    """
    What the stacked forward keeps for the manual backward: every layer's input and the head's output.

    Row r of node n is the same state in every tensor. :func:`grid_rows` and the loss builders
    below use the step-major layout ``r = t * B + i`` (step t of trace i); any other layout works
    with a ``loss_fn`` that knows it.

    :param inputs: Features fed to the first layer, shape (N, n, features_dim), in the compute dtype.
    :param hidden: Output of every hidden layer after its activation, each (N, n, units).
    :param head_out: Output of the head (the distribution's parameters), (N, n, P), float32.
    """

    inputs: th.Tensor
    hidden: list[th.Tensor]
    head_out: th.Tensor

    @property
    def n_nodes(self) -> int:
        """Number of stacked networks N."""
        return int(self.head_out.shape[0])

    @property
    def n_rows(self) -> int:
        """Number of rows n per network."""
        return int(self.head_out.shape[1])

    def rows(self, start: int, stop: int) -> StackedActivations:
        """:return: A view of rows ``start:stop`` of every tensor (no copy)."""
        return StackedActivations(
            inputs=self.inputs[:, start:stop],
            hidden=[h[:, start:stop] for h in self.hidden],
            head_out=self.head_out[:, start:stop],
        )


@dataclass(frozen=True)
class _Slot:
    # one entry of policy.parameters(): kind "weight"/"bias" of layer `layer`, or an "extra",
    # "constant" or "tied" parameter `name`
    kind: str
    layer: int = -1
    name: str = ""


def _activation_backward(module: nn.Module, output: th.Tensor, grad_output: th.Tensor) -> th.Tensor:
    """d loss / d pre-activation from d loss / d output, using the activation's output only."""
    if isinstance(module, nn.Tanh):
        return grad_output * (1.0 - output * output)
    if isinstance(module, nn.ReLU):
        return grad_output * (output > 0).to(grad_output.dtype)
    if isinstance(module, nn.LeakyReLU):
        # the output has the sign of the input for a positive slope (checked in supports)
        slope = th.where(output > 0, 1.0, module.negative_slope).to(grad_output.dtype)
        return grad_output * slope
    if isinstance(module, nn.Sigmoid):
        return grad_output * (output * (1.0 - output))
    return grad_output  # nn.Identity


def _apply_activation_(module: nn.Module, x: th.Tensor) -> None:
    """The activation in place on ``x`` (a view into the activations' buffer)."""
    if isinstance(module, nn.Tanh):
        x.tanh_()
    elif isinstance(module, nn.ReLU):
        x.relu_()
    elif isinstance(module, nn.LeakyReLU):
        th.nn.functional.leaky_relu_(x, module.negative_slope)
    elif isinstance(module, nn.Sigmoid):
        x.sigmoid_()


def _unsupported_reason(policy: nn.Module) -> str | None:
    """Why ``policy`` cannot use the stacked fast path, or None if it can."""
    for name in ("features_extractor", "policy_net", "action_net", "action_dist", "observation_space"):
        if not hasattr(policy, name):
            return f"the policy has no attribute {name!r} (expected a FedPolicy)"
    extractor = policy.features_extractor
    if not isinstance(extractor, FlattenExtractor) or any(True for _ in extractor.parameters()):
        return f"features extractor {type(extractor).__name__} is not a parameter-free FlattenExtractor"
    if isinstance(policy.observation_space, spaces.Dict | spaces.Tuple):
        return f"observation space {policy.observation_space} is not a single array"
    if not isinstance(policy.action_dist, SUPPORTED_DISTRIBUTIONS):
        return f"distribution {type(policy.action_dist).__name__} is not one of {SUPPORTED_DISTRIBUTIONS}"
    modules = list(policy.policy_net) if isinstance(policy.policy_net, nn.Sequential) else None
    if modules is None or len(modules) % 2 != 0:
        return "policy_net is not a Sequential of (Linear, activation) pairs"
    for linear, activation in zip(modules[0::2], modules[1::2]):
        if not isinstance(linear, nn.Linear) or linear.bias is None:
            return f"policy_net holds {type(linear).__name__} where a Linear with bias is expected"
        if not isinstance(activation, SUPPORTED_ACTIVATIONS) or any(True for _ in activation.parameters()):
            return f"activation {type(activation).__name__} is not one of {SUPPORTED_ACTIVATIONS}"
        if isinstance(activation, nn.LeakyReLU) and not activation.negative_slope > 0:
            return f"LeakyReLU needs a positive negative_slope, got {activation.negative_slope}"
    if not isinstance(policy.action_net, nn.Linear) or policy.action_net.bias is None:
        return f"action_net is {type(policy.action_net).__name__}, not one Linear with bias"
    for name, _ in policy.named_parameters():
        known = (*EXTRA_PARAMETERS, *HEAD_CONSTANTS, *TIED_ROWS)
        if not (name in known or name.startswith(("policy_net.", "action_net."))):
            return f"parameter {name!r} is neither in the MLP nor one of {known}"
    return None


def _fresh_distribution(policy: nn.Module) -> Distribution:
    """A new, unparametrised distribution object like ``policy.action_dist``."""
    source = policy.action_dist
    if isinstance(source, HybridDistribution):
        return HybridDistribution(
            source.flight_dim,
            source.n_elements,
            source.n_levels,
            output_activation=source.output_activation,
            epsilon=source.flight_dist.epsilon,
        )
    return make_fed_distribution(policy.action_space)


class StackedMLP:
    """
    The MLPs of N node policies stacked for one batched forward and a manual backward.

    The parameters are copied from ``policies`` when the object is built (and again by
    :meth:`load`); the stacked tensors take no part in autograd and are never written back.
    Node n's gradient is the gradient of node n's loss w.r.t. node n's parameters, so
    ``gradients(...)[n]`` equals ``flat_grad(loss_n, list(policies[n].parameters()))``.

    :param policies: N policies of the same architecture (see :meth:`supports`).
    :param precision: ``"fp32"`` (default, exact up to summation order) or ``"bf16"``: weights and
        activations in bfloat16 for the matrix products, head outputs, log-probabilities and
        gradients in float32. Importance weights need float32 log-ratios: use ``"fp32"`` for
        the SVRPG master.
    """

    def __init__(self, policies: Sequence[nn.Module], precision: str = "fp32"):
        policies = list(policies)
        if len(policies) == 0:
            raise ValueError("policies: expected at least one policy, got an empty sequence")
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
        for index, policy in enumerate(policies):
            reason = _unsupported_reason(policy)
            if reason is not None:
                raise ValueError(f"policies[{index}] cannot be stacked: {reason}")
        reference = policies[0]
        shapes = [(name, tuple(p.shape)) for name, p in reference.named_parameters()]
        for index, policy in enumerate(policies[1:], start=1):
            other = [(name, tuple(p.shape)) for name, p in policy.named_parameters()]
            if other != shapes or [type(m) for m in policy.policy_net] != [
                type(m) for m in reference.policy_net
            ]:
                raise ValueError(
                    f"policies[{index}] does not have the architecture of policies[0]: {other} vs {shapes}"
                )
            if type(policy.action_dist) is not type(reference.action_dist):
                raise ValueError(
                    f"policies[{index}] has distribution {type(policy.action_dist).__name__}, "
                    f"policies[0] {type(reference.action_dist).__name__}"
                )

        self.precision = precision
        self.dtype = th.bfloat16 if precision == "bf16" else th.float32
        self.n_nodes = len(policies)
        self.observation_space = reference.observation_space
        self.action_space = reference.action_space
        self.normalize_images = bool(getattr(reference, "normalize_images", True))
        # Own object: distributions keep the state of their last proba_distribution call.
        self.action_dist: Distribution = _fresh_distribution(reference)
        modules = list(reference.policy_net)
        self.activation_modules: list[nn.Module] = modules[1::2]
        linears: list[nn.Linear] = [*modules[0::2], reference.action_net]
        self.n_layers = len(linears)

        # The order of policy.parameters(): weights and biases of the layers, and the extras.
        module_layer = {f"policy_net.{2 * z}": z for z in range(len(modules) // 2)}
        module_layer["action_net"] = self.n_layers - 1
        self._slots: list[_Slot] = []
        for name, _ in reference.named_parameters():
            if name in EXTRA_PARAMETERS:
                self._slots.append(_Slot("extra", name=name))
            elif name in HEAD_CONSTANTS:
                self._slots.append(_Slot("constant", name=name))
            elif name in TIED_ROWS:
                self._slots.append(_Slot("tied", name=name))
            else:
                module, kind = name.rsplit(".", 1)
                self._slots.append(_Slot(kind, layer=module_layer[module]))
        self.n_params = sum(p.numel() for p in reference.parameters())

        device = next(reference.parameters()).device
        self.device = device
        self.weights = [
            th.empty((self.n_nodes, lin.out_features, lin.in_features), dtype=self.dtype, device=device)
            for lin in linears
        ]
        self.biases = [
            th.empty((self.n_nodes, lin.out_features), dtype=self.dtype, device=device) for lin in linears
        ]
        self.extras: dict[str, th.Tensor] = {
            slot.name: th.empty(
                (self.n_nodes, *getattr(reference, slot.name).shape), dtype=th.float32, device=device
            )
            for slot in self._slots
            if slot.kind == "extra"
        }
        #: the state-independent head outputs, (N, width) each, in the head's column order
        self.constants: dict[str, th.Tensor] = {
            slot.name: th.empty(
                (self.n_nodes, getattr(reference, slot.name).numel()), dtype=th.float32, device=device
            )
            for slot in self._slots
            if slot.kind == "constant"
        }
        #: the width of each row tied to a constant (it repeats over the constant's blocks)
        self.tied_widths: dict[str, int] = {
            slot.name: getattr(reference, slot.name).numel() for slot in self._slots if slot.kind == "tied"
        }
        #: the Linear head's outputs come first in a row of the head, then the constants
        self.linear_head_width = int(reference.action_net.out_features)
        self.head_width = self.linear_head_width + sum(c.shape[1] for c in self.constants.values())
        self.load(policies)

    @staticmethod
    def supports(policy: nn.Module) -> bool:
        """
        Whether ``policy`` can use the stacked fast path.

        True for a FedPolicy with a parameter-free ``FlattenExtractor`` on a single-array
        observation space, a ``policy_net`` of (Linear, Tanh/ReLU/LeakyReLU/Sigmoid/Identity)
        pairs, one Linear ``action_net`` and one of the hybrid, categorical, multi-categorical,
        Bernoulli or diagonal Gaussian distributions. Otherwise use the autograd path.

        :param policy: The policy.
        :return: Whether it is supported.
        """
        return _unsupported_reason(policy) is None

    @property
    def constant_phase_logits(self) -> bool:
        """Whether the phase logits are a head constant, the same in every row
        (``FedPolicy(phase_logits="constant")``): sampling and the head gradient then compute their
        softmax once per node."""
        return "phase_logits" in self.constants

    @property
    def widths(self) -> list[int]:
        """Output width of every layer (hidden layers, then the head's P, constants included)."""
        return [int(w.shape[1]) for w in self.weights[:-1]] + [self.head_width]

    @property
    def features_dim(self) -> int:
        """Input width of the first layer."""
        return int(self.weights[0].shape[2])

    def load(self, policies: Sequence[nn.Module]) -> None:
        """
        Copy the current parameters of ``policies`` into the stacked tensors (no autograd).

        :param policies: N policies of the architecture this object was built for.
        """
        policies = list(policies)
        if len(policies) != self.n_nodes:
            raise ValueError(f"policies: expected {self.n_nodes} policies, got {len(policies)}")
        tied_rows: list[tuple[int, str, th.Tensor]] = []
        with th.no_grad():
            for node, policy in enumerate(policies):
                for slot, param in zip(self._slots, policy.parameters(), strict=True):
                    if slot.kind == "weight":
                        self.weights[slot.layer][node].copy_(param)
                    elif slot.kind == "bias":
                        self.biases[slot.layer][node].copy_(param)
                    elif slot.kind == "constant":
                        self.constants[slot.name][node].copy_(param.reshape(-1))
                    elif slot.kind == "tied":
                        tied_rows.append((node, slot.name, param))
                    else:
                        self.extras[slot.name][node].copy_(param)
            # after every constant is in place: z[m, l] = b[m, l] + c[l]
            for node, name, row in tied_rows:
                self.constants[TIED_ROWS[name]][node].view(-1, row.numel()).add_(row.reshape(1, -1))

    # --- forward ---------------------------------------------------------------------------------

    def features(self, obs: th.Tensor) -> th.Tensor:
        """
        The features extractor (SB3's preprocessing, then flatten) on stacked observations.

        :param obs: Observations, shape (N, n, *obs_shape).
        :return: Features, shape (N, n, features_dim), in the compute dtype.
        """
        n_nodes, n_rows = obs.shape[:2]
        flat = obs.reshape(n_nodes * n_rows, *obs.shape[2:])
        features = preprocess_obs(flat, self.observation_space, normalize_images=self.normalize_images)
        assert isinstance(features, th.Tensor)
        return features.reshape(n_nodes, n_rows, -1).to(self.dtype)

    def allocate(self, n_rows: int) -> StackedActivations:
        """
        Uninitialised activation buffers for ``n_rows`` rows per node (filled by :meth:`forward_into`).

        :param n_rows: Rows per node.
        :return: The buffers.
        """
        empty = dict(dtype=self.dtype, device=self.device)
        return StackedActivations(
            inputs=th.empty((self.n_nodes, n_rows, self.features_dim), **empty),
            hidden=[th.empty((self.n_nodes, n_rows, w), **empty) for w in self.widths[:-1]],
            head_out=th.empty((self.n_nodes, n_rows, self.widths[-1]), dtype=th.float32, device=self.device),
        )

    def forward_into(self, obs: th.Tensor, out: StackedActivations) -> th.Tensor:
        """
        The stacked forward of ``obs``, written into ``out`` (e.g. ``buffers.rows(t * B, (t + 1) * B)``).

        :param obs: Observations, shape (N, n, *obs_shape), n = ``out.n_rows``.
        :param out: Where every layer's input and the head output go.
        :return: ``out.head_out`` (float32, (N, n, P)).
        """
        if obs.shape[0] != self.n_nodes:
            raise ValueError(f"obs: expected {self.n_nodes} nodes in dim 0, got shape {tuple(obs.shape)}")
        with th.no_grad():
            out.inputs.copy_(self.features(obs))
            x = out.inputs
            for z, activation in enumerate(self.activation_modules):
                self._linear_into(z, x, out.hidden[z])
                _apply_activation_(activation, out.hidden[z])
                x = out.hidden[z]
            self._linear_into(self.n_layers - 1, x, out.head_out[..., : self.linear_head_width])
            start = self.linear_head_width
            for constant in self.constants.values():
                stop = start + constant.shape[1]
                out.head_out[..., start:stop].copy_(constant.unsqueeze(1).expand(-1, out.n_rows, -1))
                start = stop
        return out.head_out

    def _linear_into(self, z: int, x: th.Tensor, out: th.Tensor) -> None:
        # Node by node, the very call F.linear makes (addmm with the transposed weight): node n's
        # rows get the same floats whether it is stacked with others or alone, and the same as the
        # policy's own forward. A batched baddbmm can round differently with the batch size; the
        # loop over N costs nothing measurable next to the products (see benchmarks/mlp_arithmetic.py).
        weight, bias = self.weights[z], self.biases[z]
        for node in range(self.n_nodes):
            if out.dtype == weight.dtype:
                th.addmm(bias[node], x[node], weight[node].t(), out=out[node])
            else:  # bf16 products, the head's output (the distribution's parameters) in float32
                out[node].copy_(th.addmm(bias[node], x[node], weight[node].t()))

    def forward(self, obs: th.Tensor) -> StackedActivations:
        """
        The stacked forward, keeping every layer's activations for :meth:`gradients`.

        :param obs: Observations, shape (N, n, *obs_shape).
        :return: The activations.
        """
        out = self.allocate(int(obs.shape[1]))
        self.forward_into(obs, out)
        return out

    # --- backward --------------------------------------------------------------------------------

    def backward(self, activations: StackedActivations, grad_head: th.Tensor) -> list[th.Tensor]:
        """
        The manual backward: weight and bias gradients of every layer from d loss / d head output.

        No forward is recomputed: the hidden layers' derivatives come from their kept outputs.

        :param activations: What :meth:`forward` (or the sampling pass) kept.
        :param grad_head: d loss / d head output, shape (N, n, P), zero on rows that do not count
            (the columns of the head constants are not used here, see :meth:`gradients`).
        :return: Per layer z, the gradients ``[dW_0, db_0, dW_1, db_1, ...]`` (float32), each
            (N, *param_shape).
        """
        with th.no_grad():
            grad = grad_head[..., : self.linear_head_width].to(self.dtype)
            inputs = [activations.inputs, *activations.hidden]
            grads: list[th.Tensor | None] = [None] * (2 * self.n_layers)
            for z in reversed(range(self.n_layers)):
                x = inputs[z]
                # (N, out, n) @ (N, n, in): the weight gradient sums over all rows of all traces at once
                grads[2 * z] = th.bmm(grad.transpose(1, 2), x).float()
                grads[2 * z + 1] = grad.sum(dim=1, dtype=th.float32)
                if z == 0:
                    break
                grad = _activation_backward(self.activation_modules[z - 1], x, th.bmm(grad, self.weights[z]))
        return grads  # type: ignore[return-value]

    def gradients(self, activations: StackedActivations, loss_fn: LossFn) -> tuple[th.Tensor, th.Tensor]:
        """
        Every node's flat gradient of its loss, in the order of ``policy.parameters()``.

        Autograd differentiates ``loss_fn`` w.r.t. the head outputs (a leaf tensor) and the extra
        parameters (``log_std``); :meth:`backward` does the MLP. Node n's loss must depend on
        node n's rows and extras only (all loss builders of this module do).

        :param activations: What :meth:`forward` (or the sampling pass) kept.
        :param loss_fn: ``loss_fn(head_out, extra_params) -> losses (N,)``, differentiable.
        :return: Gradients (N, D) and losses (N,) (detached), float32.
        """
        closed_form = getattr(loss_fn, "head_gradient", None)
        if closed_form is not None and not self.extras:
            found_closed = closed_form(activations.head_out, constant_logits=self.constant_phase_logits)
            if found_closed is not None:
                losses, grad_head = found_closed
                flat = self._flat(self.backward(activations, grad_head), {}, self._constant_grads(grad_head))
                return flat, losses.detach()
        head = activations.head_out.detach().requires_grad_(True)
        extras = {name: value.detach().clone().requires_grad_(True) for name, value in self.extras.items()}
        with th.enable_grad():
            losses = loss_fn(head, extras)
            if losses.shape != (self.n_nodes,):
                raise ValueError(
                    f"loss_fn must return one loss per node, shape ({self.n_nodes},), got {tuple(losses.shape)}"
                )
            leaves = [head, *extras.values()]
            found = th.autograd.grad(losses.sum(), leaves, allow_unused=True)
        grad_head = found[0] if found[0] is not None else th.zeros_like(head)
        grad_extras = {
            name: th.zeros_like(value) if g is None else g
            for (name, value), g in zip(extras.items(), found[1:])
        }
        flat = self._flat(self.backward(activations, grad_head), grad_extras, self._constant_grads(grad_head))
        return flat, losses.detach()

    def _constant_grads(self, grad_head: th.Tensor) -> dict[str, th.Tensor]:
        # a constant output is the same parameter in every row: its gradient sums the rows'
        grads, start = {}, self.linear_head_width
        for name, constant in self.constants.items():
            stop = start + constant.shape[1]
            grads[name] = grad_head[..., start:stop].sum(dim=1, dtype=th.float32)
            start = stop
        return grads

    def _flat(
        self,
        layer_grads: list[th.Tensor],
        grad_extras: dict[str, th.Tensor],
        grad_constants: dict[str, th.Tensor],
    ) -> th.Tensor:
        # (N, D) in the order of policy.parameters()
        pieces = []
        for slot in self._slots:
            if slot.kind == "extra":
                pieces.append(grad_extras[slot.name].reshape(self.n_nodes, -1))
            elif slot.kind == "constant":
                pieces.append(grad_constants[slot.name])
            elif slot.kind == "tied":
                grad = grad_constants[TIED_ROWS[slot.name]]
                pieces.append(grad.reshape(self.n_nodes, -1, self.tied_widths[slot.name]).sum(dim=1))
            else:
                index = 2 * slot.layer + (1 if slot.kind == "bias" else 0)
                pieces.append(layer_grads[index].reshape(self.n_nodes, -1))
        return th.cat(pieces, dim=1)


# --- traces on a common grid, and the loss builders ----------------------------------------------


@dataclass
class TraceGrid:
    """
    The traces of N nodes padded to one (N, B, T) grid (mask False on the padding).

    :param observations: (N, B, T, *obs_shape).
    :param actions: (N, B, T, *action_shape).
    :param rewards: (N, B, T).
    :param mask: (N, B, T) booleans.
    :param log_probs: Log-likelihoods under the sampling policy, (N, B, T).
    """

    observations: th.Tensor
    actions: th.Tensor
    rewards: th.Tensor
    mask: th.Tensor
    log_probs: th.Tensor

    @classmethod
    def from_traces(cls, traces: Sequence[TraceBatch], n_steps: int | None = None) -> TraceGrid:
        """
        Stack one :class:`~sb3_fed.rollout.TraceBatch` per node, padding T to the longest.

        All nodes must have the same number of traces B (FedPG draws one B per epoch), since each
        node's loss is the mean over its B traces.

        :param traces: One TraceBatch per node (array observations).
        :param n_steps: Pad T to this (default: the largest T; :func:`~sb3_fed.node_sampling.sample_nodes`'s
            activations have ``n_rows // B`` steps).
        :return: The grid.
        """
        traces = list(traces)
        if len(traces) == 0:
            raise ValueError("traces: expected one TraceBatch per node, got an empty sequence")
        if any(isinstance(t.observations, dict) for t in traces):
            raise ValueError("traces: dict observations are not supported by the stacked path")
        batch = traces[0].n_traces
        for node, node_traces in enumerate(traces):
            if node_traces.n_traces != batch:
                raise ValueError(
                    f"traces[{node}] has {node_traces.n_traces} traces, traces[0] {batch}: all nodes need the same B"
                )
        longest = max(int(t.mask.shape[1]) for t in traces)
        horizon = longest if n_steps is None else int(n_steps)
        if horizon < longest:
            raise ValueError(f"n_steps must be >= the longest trace batch ({longest} steps), got {n_steps}")

        def pad(values: th.Tensor) -> th.Tensor:
            out = values.new_zeros((batch, horizon, *values.shape[2:]))
            out[:, : values.shape[1]] = values
            return out

        return cls(
            observations=th.stack([pad(t.observations) for t in traces]),
            actions=th.stack([pad(t.actions) for t in traces]),
            rewards=th.stack([pad(t.rewards) for t in traces]),
            mask=th.stack([pad(t.mask) for t in traces]),
            log_probs=th.stack([pad(t.log_probs) for t in traces]),
        )

    @property
    def shape(self) -> tuple[int, int, int]:
        """(N, B, T)."""
        n, b, t = self.mask.shape
        return int(n), int(b), int(t)

    def observation_rows(self) -> th.Tensor:
        """:return: The observations in the step-major row layout of the activations, (N, T * B, *obs_shape)."""
        n, b, t = self.shape
        return self.observations.transpose(1, 2).reshape(n, t * b, *self.observations.shape[3:])


def grid_rows(values: th.Tensor, n_traces: int) -> th.Tensor:
    """
    Per-row values (N, T * B, ...) in the step-major layout, as (N, B, T, ...) (a view).

    :param values: Shape (N, T * B, ...).
    :param n_traces: B.
    :return: Shape (N, B, T, ...).
    """
    n, rows = values.shape[:2]
    return values.reshape(n, rows // n_traces, n_traces, *values.shape[2:]).transpose(1, 2)


def distribution_log_probs(
    action_dist: Distribution,
    head_out: th.Tensor,
    actions: th.Tensor,
    extras: dict[str, th.Tensor] | None = None,
) -> th.Tensor:
    """
    log pi(a | s) of every row of every node through the policy's distribution object.

    :param action_dist: The distribution object (its state is overwritten).
    :param head_out: Head outputs, (N, n, P).
    :param actions: The actions of the rows, (N, n, *action_shape) (as the policy sampled them).
    :param extras: Stacked extra parameters, e.g. ``{"log_std": (N, d)}`` for the Gaussian.
    :return: Shape (N, n), differentiable w.r.t. ``head_out`` and ``extras``.
    """
    n_nodes, n_rows, width = head_out.shape
    flat_head = head_out.reshape(n_nodes * n_rows, width)
    flat_actions = actions.reshape(n_nodes * n_rows, *actions.shape[2:])
    if isinstance(action_dist, DiagGaussianDistribution):
        if extras is None or "log_std" not in extras:
            raise ValueError("extras: the diagonal Gaussian needs the stacked 'log_std'")
        log_std = extras["log_std"]
        rows_log_std = (
            log_std.unsqueeze(1).expand(n_nodes, n_rows, *log_std.shape[1:]).reshape(flat_head.shape)
        )
        dist = action_dist.proba_distribution(flat_head, rows_log_std)
        return dist.log_prob(flat_actions.reshape(n_nodes * n_rows, -1)).reshape(n_nodes, n_rows)
    if isinstance(action_dist, CategoricalDistribution):
        flat_actions = flat_actions.long().flatten()
    dist = action_dist.proba_distribution(flat_head)
    return dist.log_prob(flat_actions).reshape(n_nodes, n_rows)


def _grid_log_probs(
    action_dist: Distribution, head_out: th.Tensor, grid_actions: th.Tensor, extras: dict[str, th.Tensor]
) -> th.Tensor:
    # (N, B, T, ...) actions -> step-major rows -> log-probs back on the (N, B, T) grid
    n, b, t = grid_actions.shape[:3]
    rows = grid_actions.transpose(1, 2).reshape(n, t * b, *grid_actions.shape[3:])
    return grid_rows(distribution_log_probs(action_dist, head_out, rows, extras), b)


def gpomdp_loss_fn(
    action_dist: Distribution, actions: th.Tensor, weights: th.Tensor, mask: th.Tensor
) -> LossFn:
    """
    The local GPOMDP loss of every node, 1/B sum_i L_i with L_i = -sum_t A_i[t] log pi(a_i[t] | s_i[t]).

    Its gradient is mu_n of Eq. (localG) (paper Sec. IV.A), the same as
    ``gpomdp_surrogate(policy_log_probs(policy, traces), weights, mask).mean()`` node by node.
    The activations must be in the step-major layout of :meth:`TraceGrid.observation_rows`
    (which :func:`~sb3_fed.node_sampling.sample_nodes` uses).

    :param action_dist: The stacked networks' distribution object (``StackedMLP.action_dist``).
    :param actions: Sampled actions, (N, B, T, *action_shape).
    :param weights: Per-step coefficients A (e.g. :func:`~sb3_fed.estimators.gpomdp_weights` of
        each node), (N, B, T), detached; any per-step weighting goes here.
    :param mask: Valid steps, (N, B, T).
    :return: The ``loss_fn`` for :meth:`StackedMLP.gradients`.
    """
    _check_grid(actions, weights, mask)
    return _GPOMDPLoss(action_dist, actions, weights, mask)


class _GPOMDPLoss:
    # The loss of gpomdp_loss_fn: a plain loss_fn, plus the closed-form head gradient of the hybrid case.

    def __init__(self, action_dist: Distribution, actions: th.Tensor, weights: th.Tensor, mask: th.Tensor):
        self.action_dist, self.actions, self.weights, self.mask = action_dist, actions, weights, mask

    def __call__(self, head_out: th.Tensor, extras: dict[str, th.Tensor]) -> th.Tensor:
        log_probs = _grid_log_probs(self.action_dist, head_out, self.actions, extras)
        return gpomdp_surrogate(log_probs, self.weights, self.mask).mean(dim=-1)

    def head_gradient(
        self, head_out: th.Tensor, constant_logits: bool = False
    ) -> tuple[th.Tensor, th.Tensor] | None:
        if not isinstance(self.action_dist, HybridDistribution):
            return None
        n_traces = self.mask.shape[1]
        # d loss / d log pi of every step: -A[t] / B on valid steps (gpomdp_surrogate, mean over B)
        coef = th.where(self.mask, -self.weights / n_traces, th.zeros_like(self.weights))
        return hybrid_head_gradient(self.action_dist, head_out, self.actions, lambda _: coef, constant_logits)


def factored_loss_fn(
    action_dist: HybridDistribution, actions: th.Tensor, weights: th.Tensor, mask: th.Tensor
) -> LossFn:
    """
    The local GPOMDP loss with one coefficient per action component (the factored credit).

    L_i = -sum_t [W_flight[i, t] log pi_flight(a_i[t] | s_i[t]) + W_ris[i, t] log pi_ris(a_i[t] | s_i[t])],
    averaged over the B traces of each node (:class:`~sb3_fed.credit.FactoredCredit`).

    :param action_dist: The stacked networks' hybrid distribution.
    :param actions: Sampled actions, (N, B, T, flight_dim + n_elements).
    :param weights: Per-component coefficients, (N, 2, B, T): the flight's, then the phases'.
    :param mask: Valid steps, (N, B, T).
    :return: The ``loss_fn`` for :meth:`StackedMLP.gradients`.
    """
    if not isinstance(action_dist, HybridDistribution):
        raise ValueError(f"the factored loss needs the hybrid action's distribution, got {action_dist}")
    if weights.dim() != 4 or weights.shape[1] != 2:
        raise ValueError(f"weights: expected shape (N, 2, B, T), got {tuple(weights.shape)}")
    _check_grid(actions, weights[:, 0], mask)
    return _FactoredGPOMDPLoss(action_dist, actions, weights, mask)


class _FactoredGPOMDPLoss:
    # The loss of factored_loss_fn, with the closed-form head gradient.

    def __init__(
        self, action_dist: HybridDistribution, actions: th.Tensor, weights: th.Tensor, mask: th.Tensor
    ):
        self.action_dist, self.actions, self.weights, self.mask = action_dist, actions, weights, mask

    def _coefficients(self, log_probs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        n_traces = self.mask.shape[1]
        zero = th.zeros_like(self.weights[:, 0])
        return tuple(  # type: ignore[return-value]
            th.where(self.mask, -self.weights[:, k] / n_traces, zero) for k in range(2)
        )

    def head_gradient(
        self, head_out: th.Tensor, constant_logits: bool = False
    ) -> tuple[th.Tensor, th.Tensor]:
        return hybrid_head_gradient(
            self.action_dist, head_out, self.actions, self._coefficients, constant_logits
        )

    def __call__(self, head_out: th.Tensor, extras: dict[str, th.Tensor]) -> th.Tensor:
        n, b, t = self.mask.shape
        rows = self.actions.transpose(1, 2).reshape(n * t * b, -1)
        dist = self.action_dist.proba_distribution(head_out.reshape(n * t * b, -1))
        components = dist.component_log_probs(rows).reshape(2, n, t, b).permute(1, 0, 3, 2)
        terms = th.where(self.mask.unsqueeze(1), self.weights * components, th.zeros_like(components))
        return -terms.sum(dim=(1, 3)).mean(dim=-1)


def hybrid_head_gradient(
    dist: HybridDistribution,
    head_out: th.Tensor,
    actions: th.Tensor,
    coefficients: Callable[[th.Tensor], th.Tensor | tuple[th.Tensor, th.Tensor]],
    constant_logits: bool = False,
) -> tuple[th.Tensor, th.Tensor]:
    """
    Losses sum_{i,t} c[i, t] log pi(a[i, t] | s[i, t]) per node and their gradient w.r.t. the head, in closed form.

    For the categorical phases d log pi / d logit = onehot(a) - softmax, so the gradient of the
    (N, n, M, C) logits is one pass over the softmax and a scatter at the sampled levels, instead
    of autograd's log-softmax and gather backward (several passes over the largest tensor of the
    gradient). The few Beta parameters go through autograd. The coefficients c may depend on the
    log-likelihoods (importance weights) and are treated as constants, as detached weights are.

    :param dist: The hybrid distribution object.
    :param head_out: Head outputs, (N, n, P), rows step-major over the (B, T) grid.
    :param actions: Actions on the grid, (N, B, T, flight_dim + n_elements).
    :param coefficients: ``log_probs (N, B, T) -> c (N, B, T)`` (zero on padding), or a pair
        ``(c_flight, c_ris)`` of such tensors: one coefficient per action component (the factored
        credit of :mod:`sb3_fed.credit`).
    :param constant_logits: The phase logits are the same in every row (a head constant, as with
        ``FedPolicy(phase_logits="constant")``): their sigmoid, log-softmax and softmax are computed
        on one row per node. The result is the same, bit for bit.
    :return: Losses (N,) and d losses / d head_out (N, n, P).
    """
    n_nodes, n_rows, _ = head_out.shape
    flight_dim, n_elements, n_levels = dist.flight_dim, dist.n_elements, dist.n_levels
    n_traces = actions.shape[1]
    rows = actions.transpose(1, 2).reshape(n_nodes, n_rows, -1)
    flight, ris = rows.split([flight_dim, n_elements], dim=-1)
    head = head_out.detach()
    beta_params = head[..., : 2 * flight_dim].clone().requires_grad_(True)
    with th.enable_grad():
        flight_log_probs = (
            dist.flight_dist.proba_distribution(beta_params.reshape(-1, 2 * flight_dim))
            .log_prob(flight.reshape(-1, flight_dim))
            .reshape(n_nodes, n_rows)
        )
    logits = head[..., 2 * flight_dim :].reshape(n_nodes, n_rows, n_elements, n_levels)
    if constant_logits:
        logits = logits[:, :1]
    if dist.output_activation == "sigmoid":
        logits = th.sigmoid(logits)
    level_log_probs = th.log_softmax(logits, dim=-1)
    index = ris.long().unsqueeze(-1)
    grid_shape = (n_nodes, n_rows, n_elements, n_levels)
    ris_log_probs = level_log_probs.expand(grid_shape).gather(-1, index).squeeze(-1).sum(dim=-1)
    flight_grid = grid_rows(flight_log_probs.detach(), n_traces)
    ris_grid = grid_rows(ris_log_probs, n_traces)
    log_probs = flight_grid + ris_grid
    coef = coefficients(log_probs)
    if isinstance(coef, tuple):
        flight_coef, ris_coef = (c.detach() for c in coef)
        losses = (flight_coef * flight_grid + ris_coef * ris_grid).sum(dim=(1, 2))
    else:
        flight_coef = ris_coef = coef.detach()
        losses = (flight_coef * log_probs).sum(dim=(1, 2))
    flight_rows = flight_coef.transpose(1, 2).reshape(n_nodes, n_rows)
    coef_rows = ris_coef.transpose(1, 2).reshape(n_nodes, n_rows)
    (grad_beta,) = th.autograd.grad(flight_log_probs, beta_params, grad_outputs=flight_rows)
    # c * (onehot - softmax), built in the log-softmax's buffer (or from the one row of constant logits)
    if constant_logits:
        grad_logits = level_log_probs.exp().expand(grid_shape) * -coef_rows[..., None, None]
    else:
        grad_logits = level_log_probs.exp_().mul_(-coef_rows[..., None, None])
    grad_logits.scatter_add_(-1, index, coef_rows[..., None, None].expand(index.shape).to(grad_logits.dtype))
    if dist.output_activation == "sigmoid":
        grad_logits.mul_(logits * (1.0 - logits))
    grad_head = th.cat([grad_beta, grad_logits.reshape(n_nodes, n_rows, n_elements * n_levels)], dim=-1)
    return losses, grad_head


class SnapshotSurrogate:
    """
    The importance-weighted GPOMDP loss at the snapshot theta_tilde (paper Eq. (IW), SVRPG).

    ``(1/b) sum_j w_j L_j(theta_tilde)`` with the trajectory weights
    w_j = min(p(tau_j | theta_tilde) / p(tau_j | theta_m), clip) (``iw="trajectory"``), or
    ``(1/b) sum_j L_j`` with the step weights of the prefixes folded into A (``"per_step"``);
    the weights are detached, so its gradient is (1/b) sum_j w_j g(tau_j | theta_tilde). The
    log-ratios are taken in float32 from the snapshot log-likelihoods this loss computes and the
    behaviour log-likelihoods of the sampling pass (``TraceBatch.log_probs``), which are the very
    values the theta_m gradient used: nothing is computed twice.

    After a call, :attr:`trajectory_weights` (N, B) holds the trajectory-level weights (for the
    effective sample size and the largest weight of the master's log).

    :param action_dist: The snapshot networks' distribution object (``StackedMLP.action_dist``).
    :param actions: Sampled actions, (N, B, T, *action_shape).
    :param weights: GPOMDP coefficients A, (N, B, T).
    :param mask: Valid steps, (N, B, T).
    :param behaviour_log_probs: log pi_m(a | s) of the sampling policy, (N, B, T).
    :param iw: ``"trajectory"`` or ``"per_step"`` (see :func:`~sb3_fed.estimators.importance_log_weights`).
    :param clip: Truncation of the weights, or None.
    """

    def __init__(
        self,
        action_dist: Distribution,
        actions: th.Tensor,
        weights: th.Tensor,
        mask: th.Tensor,
        behaviour_log_probs: th.Tensor,
        iw: str = "trajectory",
        clip: float | None = 10.0,
    ):
        if iw not in IW_MODES:
            raise ValueError(f"iw must be one of {IW_MODES}, got {iw!r}")
        _check_grid(actions, weights, mask)
        if behaviour_log_probs.shape != mask.shape:
            raise ValueError(
                f"behaviour_log_probs: expected shape {tuple(mask.shape)}, got {tuple(behaviour_log_probs.shape)}"
            )
        self.action_dist = action_dist
        self.actions = actions
        self.weights = weights
        self.mask = mask
        self.behaviour_log_probs = behaviour_log_probs.float()
        self.iw = iw
        self.clip = clip
        self.trajectory_weights: th.Tensor | None = None
        self.snapshot_log_probs: th.Tensor | None = None

    def _coefficients(self, log_probs: th.Tensor) -> th.Tensor:
        # d loss / d log pi_tilde per step, with the weights taken from the log-likelihoods (detached)
        log_probs = log_probs.detach()
        self.snapshot_log_probs = log_probs
        traj_w = importance_weights(
            importance_log_weights(log_probs, self.behaviour_log_probs, self.mask, "trajectory"), self.clip
        )
        self.trajectory_weights = traj_w
        weights = self.weights
        if self.iw == "trajectory":
            weights = weights * traj_w.unsqueeze(-1)
        else:
            weights = weights * importance_weights(
                importance_log_weights(log_probs, self.behaviour_log_probs, self.mask, "per_step"), self.clip
            )
        return th.where(self.mask, -weights / self.mask.shape[1], th.zeros_like(weights))

    def head_gradient(
        self, head_out: th.Tensor, constant_logits: bool = False
    ) -> tuple[th.Tensor, th.Tensor] | None:
        """The closed-form head gradient of the hybrid action (see :func:`hybrid_head_gradient`), else None."""
        if not isinstance(self.action_dist, HybridDistribution):
            return None
        return hybrid_head_gradient(
            self.action_dist, head_out.float(), self.actions, self._coefficients, constant_logits
        )

    def __call__(self, head_out: th.Tensor, extras: dict[str, th.Tensor]) -> th.Tensor:
        log_probs = _grid_log_probs(self.action_dist, head_out.float(), self.actions, extras)
        self.snapshot_log_probs = log_probs.detach()
        traj_w = importance_weights(
            importance_log_weights(log_probs, self.behaviour_log_probs, self.mask, "trajectory"), self.clip
        )
        self.trajectory_weights = traj_w
        if self.iw == "trajectory":
            return (traj_w * gpomdp_surrogate(log_probs, self.weights, self.mask)).mean(dim=-1)
        step_w = importance_weights(
            importance_log_weights(log_probs, self.behaviour_log_probs, self.mask, "per_step"), self.clip
        )
        return gpomdp_surrogate(log_probs, self.weights * step_w, self.mask).mean(dim=-1)


def _check_grid(actions: th.Tensor, weights: th.Tensor, mask: th.Tensor) -> None:
    if mask.dim() != 3:
        raise ValueError(f"mask: expected shape (N, B, T), got {tuple(mask.shape)}")
    if weights.shape != mask.shape:
        raise ValueError(f"weights: expected shape {tuple(mask.shape)}, got {tuple(weights.shape)}")
    if tuple(actions.shape[:3]) != tuple(mask.shape):
        raise ValueError(f"actions: expected leading shape {tuple(mask.shape)}, got {tuple(actions.shape)}")
