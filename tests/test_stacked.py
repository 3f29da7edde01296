"""The stacked MLP's manual backward against autograd, node by node, on fixed traces.

Tolerance: in float32 the stacked weight gradients sum the rows of all traces in another order
than autograd's (step-major over the padded grid instead of the valid steps in trace order), so an
entry can differ by a few units in the last place of the largest terms of its sum: about 1e-7 of
the gradient's scale. The tests allow rtol 1e-4 and atol 1e-6 times the largest entry, well above
that rounding and far below any real error (a wrong row, sign or layer changes entries by O(1)).
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from sb3_fed.estimators import (
    flat_grad,
    gpomdp_surrogate,
    gpomdp_weights,
    importance_log_weights,
    importance_weights,
)
from sb3_fed.fedpg.policies import FedPolicy
from sb3_fed.rollout import TraceBatch, policy_log_probs
from sb3_fed.stacked import (
    SnapshotSurrogate,
    StackedMLP,
    TraceGrid,
    distribution_log_probs,
    gpomdp_loss_fn,
    grid_rows,
)

OBS = spaces.Box(-1.0, 1.0, shape=(5,), dtype=np.float32)
HYBRID = spaces.Dict(
    {"flight": spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32), "ris": spaces.MultiDiscrete([3] * 4)}
)
ACTION_SPACES = {
    "hybrid": HYBRID,
    "discrete": spaces.Discrete(2),
    "box": spaces.Box(-2.0, 2.0, shape=(3,), dtype=np.float32),
    "multidiscrete": spaces.MultiDiscrete([3, 2, 4]),
    "multibinary": spaces.MultiBinary(3),
}
N_NODES, N_TRACES, HORIZON = 3, 6, 7


def _policies(action_space: spaces.Space, n: int = N_NODES, **kwargs) -> list[FedPolicy]:
    kwargs.setdefault("net_arch", [16, 8])
    policies = []
    for node in range(n):
        th.manual_seed(node)
        policy = FedPolicy(OBS, action_space, lambda _: 1e-3, **kwargs)
        if getattr(policy, "log_std", None) is not None:
            with th.no_grad():  # distinct log_std per node, so a mixed-up node shows
                policy.log_std.uniform_(-0.5, 0.5)
        policies.append(policy)
    return policies


def _traces(policy: FedPolicy, seed: int, horizon: int = HORIZON) -> TraceBatch:
    """Fixed traces: random states, actions sampled by ``policy``, random rewards, ragged lengths."""
    gen = th.Generator().manual_seed(seed)
    obs = th.rand((N_TRACES, horizon, *OBS.shape), generator=gen) * 2 - 1
    lengths = th.randint(1, horizon + 1, (N_TRACES,), generator=gen)
    lengths[0] = horizon
    mask = th.arange(horizon)[None, :] < lengths[:, None]
    th.manual_seed(seed)
    with th.no_grad():
        actions, _ = policy(obs.reshape(-1, *OBS.shape))
    actions = actions.reshape(N_TRACES, horizon, *actions.shape[1:])
    rewards = th.randn((N_TRACES, horizon), generator=gen) * mask
    traces = TraceBatch(obs, actions, rewards, mask, th.zeros((N_TRACES, horizon)))
    traces.log_probs = policy_log_probs(policy, traces).detach()
    return traces


def _reference_gradient(policy: FedPolicy, traces: TraceBatch) -> tuple[th.Tensor, float]:
    weights = gpomdp_weights(traces.rewards, traces.mask, 0.99)
    loss = gpomdp_surrogate(policy_log_probs(policy, traces), weights, traces.mask).mean()
    return flat_grad(loss, list(policy.parameters())), float(loss.detach())


def _assert_gradients_close(actual: th.Tensor, expected: th.Tensor) -> None:
    scale = float(expected.abs().max())
    assert scale > 0
    th.testing.assert_close(actual, expected, rtol=1e-4, atol=1e-6 * scale)


def _stacked_gpomdp(stacked: StackedMLP, traces: list[TraceBatch]) -> tuple[th.Tensor, th.Tensor]:
    grid = TraceGrid.from_traces(traces)
    activations = stacked.forward(grid.observation_rows())
    weights = gpomdp_weights(grid.rewards, grid.mask, 0.99)
    return stacked.gradients(
        activations, gpomdp_loss_fn(stacked.action_dist, grid.actions, weights, grid.mask)
    )


@pytest.mark.parametrize("kind", list(ACTION_SPACES))
def test_gradients_equal_autograd_node_by_node(kind):
    policies = _policies(ACTION_SPACES[kind])
    # ragged: node 1's traces are shorter, so the grid pads it with masked steps
    traces = [_traces(p, seed=10 + n, horizon=HORIZON - 2 * (n == 1)) for n, p in enumerate(policies)]
    stacked = StackedMLP(policies)
    grads, losses = _stacked_gpomdp(stacked, traces)
    assert grads.shape == (N_NODES, sum(p.numel() for p in policies[0].parameters()))
    for node, policy in enumerate(policies):
        expected, loss = _reference_gradient(policy, traces[node])
        _assert_gradients_close(grads[node], expected)
        assert float(losses[node]) == pytest.approx(loss, rel=1e-5, abs=1e-6)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"activation_fn": nn.ReLU, "output_activation": "sigmoid"},
        {"activation_fn": nn.LeakyReLU},
        {"activation_fn": nn.Sigmoid},
        {"net_arch": []},  # the head directly on the features
    ],
)
def test_gradients_equal_autograd_other_architectures(kwargs):
    action_space = HYBRID if "output_activation" in kwargs else ACTION_SPACES["box"]
    policies = _policies(action_space, **kwargs)
    traces = [_traces(p, seed=20 + n) for n, p in enumerate(policies)]
    grads, _ = _stacked_gpomdp(StackedMLP(policies), traces)
    for node, policy in enumerate(policies):
        _assert_gradients_close(grads[node], _reference_gradient(policy, traces[node])[0])


def test_gradient_layout_follows_parameters_order():
    # the Gaussian's log_std is registered on the policy itself: it comes first in parameters()
    policies = _policies(ACTION_SPACES["box"], n=2)
    names = [name for name, _ in policies[0].named_parameters()]
    assert names[0] == "log_std"
    traces = [_traces(p, seed=30 + n) for n, p in enumerate(policies)]
    grads, _ = _stacked_gpomdp(StackedMLP(policies), traces)
    expected, _ = _reference_gradient(policies[1], traces[1])
    n_log_std = policies[1].log_std.numel()
    _assert_gradients_close(grads[1, :n_log_std], expected[:n_log_std])
    assert float(expected[:n_log_std].abs().max()) > 0


def test_load_copies_current_parameters():
    policies = _policies(HYBRID, n=2)
    stacked = StackedMLP(policies)
    with th.no_grad():
        for param in policies[1].parameters():
            param.add_(0.1)
    traces = [_traces(p, seed=40 + n) for n, p in enumerate(policies)]
    stale, _ = _stacked_gpomdp(stacked, traces)
    stacked.load(policies)
    fresh, _ = _stacked_gpomdp(stacked, traces)
    expected, _ = _reference_gradient(policies[1], traces[1])
    _assert_gradients_close(fresh[1], expected)
    assert float((stale[1] - expected).abs().max()) > 1e-3


def test_forward_equals_policy_forward_exactly():
    policies = _policies(HYBRID)
    stacked = StackedMLP(policies)
    obs = th.rand((N_NODES, 11, *OBS.shape), generator=th.Generator().manual_seed(0))
    activations = stacked.forward(obs)
    for node, policy in enumerate(policies):
        with th.no_grad():
            expected = policy.action_net(policy.policy_net(obs[node]))
        assert th.equal(activations.head_out[node], expected)


@pytest.mark.parametrize("iw", ["trajectory", "per_step"])
def test_snapshot_surrogate_equals_autograd(iw):
    current = _policies(HYBRID, n=2)
    snapshots = [copy.deepcopy(p) for p in current]
    gen = th.Generator().manual_seed(5)
    with th.no_grad():
        for snapshot in snapshots:
            for param in snapshot.parameters():
                param.add_(0.3 * th.randn(param.shape, generator=gen))
    traces = [_traces(p, seed=50 + n) for n, p in enumerate(current)]
    clip = 1.5

    stacked = StackedMLP(snapshots)
    grid = TraceGrid.from_traces(traces)
    weights = gpomdp_weights(grid.rewards, grid.mask, 0.99)
    loss_fn = SnapshotSurrogate(
        stacked.action_dist, grid.actions, weights, grid.mask, grid.log_probs, iw, clip
    )
    grads, losses = stacked.gradients(stacked.forward(grid.observation_rows()), loss_fn)

    clipped = 0
    for node, snapshot in enumerate(snapshots):
        node_traces = traces[node]
        node_weights = gpomdp_weights(node_traces.rewards, node_traces.mask, 0.99)
        snapshot_log_probs = policy_log_probs(snapshot, node_traces)
        log_w = importance_log_weights(
            snapshot_log_probs, node_traces.log_probs, node_traces.mask, "trajectory"
        )
        traj_w = importance_weights(log_w, clip)
        if iw == "trajectory":
            loss = (traj_w * gpomdp_surrogate(snapshot_log_probs, node_weights, node_traces.mask)).mean()
        else:
            step_w = importance_weights(
                importance_log_weights(
                    snapshot_log_probs, node_traces.log_probs, node_traces.mask, "per_step"
                ),
                clip,
            )
            loss = gpomdp_surrogate(snapshot_log_probs, node_weights * step_w, node_traces.mask).mean()
        _assert_gradients_close(grads[node], flat_grad(loss, list(snapshot.parameters())))
        assert float(losses[node]) == pytest.approx(float(loss.detach()), rel=1e-5, abs=1e-6)
        th.testing.assert_close(loss_fn.trajectory_weights[node], traj_w, rtol=1e-5, atol=1e-6)
        clipped += int((traj_w == clip).sum())
    assert 0 < clipped < 2 * N_TRACES  # the truncation is exercised, not everywhere


def test_bf16_gradients_near_fp32():
    policies = _policies(HYBRID)
    traces = [_traces(p, seed=60 + n) for n, p in enumerate(policies)]
    exact, _ = _stacked_gpomdp(StackedMLP(policies), traces)
    approx, _ = _stacked_gpomdp(StackedMLP(policies, precision="bf16"), traces)
    assert approx.dtype == th.float32
    cosine = th.nn.functional.cosine_similarity(approx, exact, dim=1)
    # bfloat16 keeps 8 bits of mantissa: about 0.4 % per rounding
    assert float(cosine.min()) > 0.99
    relative = (approx - exact).norm(dim=1) / exact.norm(dim=1)
    assert float(relative.max()) < 0.1


def test_grid_rows_and_log_probs_layout():
    policies = _policies(ACTION_SPACES["discrete"], n=2)
    traces = [_traces(p, seed=70 + n) for n, p in enumerate(policies)]
    stacked = StackedMLP(policies)
    grid = TraceGrid.from_traces(traces)
    activations = stacked.forward(grid.observation_rows())
    rows = grid.actions.transpose(1, 2).reshape(2, -1)
    log_probs = grid_rows(distribution_log_probs(stacked.action_dist, activations.head_out, rows), N_TRACES)
    for node in range(2):
        expected = traces[node].log_probs
        th.testing.assert_close(log_probs[node] * grid.mask[node], expected, rtol=1e-6, atol=1e-6)


class _TinyExtractor(BaseFeaturesExtractor):
    def __init__(self, observation_space: spaces.Box):
        super().__init__(observation_space, features_dim=4)
        self.linear = nn.Linear(int(np.prod(observation_space.shape)), 4)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return self.linear(observations)


def test_supports_and_bad_input():
    assert StackedMLP.supports(_policies(HYBRID, n=1)[0])
    gelu = FedPolicy(OBS, HYBRID, lambda _: 1e-3, net_arch=[8], activation_fn=nn.GELU)
    extractor = FedPolicy(OBS, HYBRID, lambda _: 1e-3, net_arch=[8], features_extractor_class=_TinyExtractor)
    assert not StackedMLP.supports(gelu)
    assert not StackedMLP.supports(extractor)
    with pytest.raises(ValueError, match=r"policies\[0\] cannot be stacked: activation GELU"):
        StackedMLP([gelu])
    with pytest.raises(ValueError, match="features extractor _TinyExtractor"):
        StackedMLP([extractor])
    other = FedPolicy(OBS, HYBRID, lambda _: 1e-3, net_arch=[8, 8])
    with pytest.raises(ValueError, match=r"policies\[1\] does not have the architecture"):
        StackedMLP([_policies(HYBRID, n=1)[0], other])
    with pytest.raises(ValueError, match="precision must be one of"):
        StackedMLP([other], precision="fp16")
    with pytest.raises(ValueError, match="at least one policy"):
        StackedMLP([])
    stacked = StackedMLP([other, other])
    with pytest.raises(ValueError, match="expected 2 policies, got 1"):
        stacked.load([other])
    activations = stacked.forward(th.zeros((2, 3, *OBS.shape)))
    with pytest.raises(ValueError, match=r"one loss per node, shape \(2,\)"):
        stacked.gradients(activations, lambda head, extras: head.sum())
    short = _traces(other, seed=1)
    long = _traces(other, seed=2)
    long.mask = long.mask[:4]
    with pytest.raises(ValueError, match=r"traces\[1\] has 4 traces, traces\[0\] 6"):
        TraceGrid.from_traces([short, long])
    with pytest.raises(ValueError, match="n_steps must be >= the longest"):
        TraceGrid.from_traces([short], n_steps=HORIZON - 1)


@pytest.mark.parametrize("output_activation", [None, "sigmoid"])
def test_closed_form_head_gradient_equals_autograd(output_activation):
    # the hybrid GPOMDP loss offers head_gradient; a plain lambda of the same loss takes autograd
    policies = _policies(HYBRID, output_activation=output_activation)
    traces = [_traces(p, seed=80 + n, horizon=HORIZON - n) for n, p in enumerate(policies)]
    stacked = StackedMLP(policies)
    grid = TraceGrid.from_traces(traces)
    activations = stacked.forward(grid.observation_rows())
    weights = gpomdp_weights(grid.rewards, grid.mask, 0.99)
    loss_fn = gpomdp_loss_fn(stacked.action_dist, grid.actions, weights, grid.mask)
    assert loss_fn.head_gradient(activations.head_out) is not None
    fast, fast_losses = stacked.gradients(activations, loss_fn)
    slow, slow_losses = stacked.gradients(activations, lambda head, extras: loss_fn(head, extras))
    _assert_gradients_close(fast, slow)
    th.testing.assert_close(fast_losses, slow_losses, rtol=1e-5, atol=1e-6)


def _constant_phase_policies(source: str = "constant", **kwargs) -> list[FedPolicy]:
    policies = _policies(HYBRID, phase_logits=source, **kwargs)
    for node, policy in enumerate(policies):
        with th.no_grad():  # distinct phase vectors per node, so a mixed-up node shows
            policy.phase_logits.copy_(th.linspace(-1.0, 1.0, policy.phase_logits.numel()) * (node + 1))
            if policy.phase_shared_logits is not None:
                policy.phase_shared_logits.copy_(th.tensor([0.5, -1.0, 2.0]) * (node - 1.5))
    return policies


@pytest.mark.parametrize("source", ["constant", "tied"])
@pytest.mark.parametrize("output_activation", [None, "sigmoid"])
def test_constant_phase_logits_gradients_equal_autograd(output_activation, source):
    # the phases are one vector per node, appended to the head's outputs; their gradient sums the
    # rows, and the tied shared row's sums the elements' too
    policies = _constant_phase_policies(source, output_activation=output_activation)
    assert all(StackedMLP.supports(p) for p in policies)
    traces = [_traces(p, seed=90 + n, horizon=HORIZON - n) for n, p in enumerate(policies)]
    stacked = StackedMLP(policies)
    grads, losses = _stacked_gpomdp(stacked, traces)
    names = [name for name, _ in policies[0].named_parameters()]
    assert names[0] == "phase_logits"  # registered on the policy: first in parameters()
    n_phase = policies[0].phase_logits.numel()
    for node, policy in enumerate(policies):
        expected, loss = _reference_gradient(policy, traces[node])
        _assert_gradients_close(grads[node], expected)
        assert float(expected[:n_phase].abs().max()) > 0
        assert float(losses[node]) == pytest.approx(loss, rel=1e-5, abs=1e-6)
        if source == "tied":  # next in parameters(): the shared row, whose gradient sums the elements'
            assert names[1] == "phase_shared_logits"
            by_element = grads[node][:n_phase].reshape(-1, 3).sum(dim=0)
            th.testing.assert_close(grads[node][n_phase : n_phase + 3], by_element, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("source", ["constant", "tied"])
def test_constant_phase_logits_forward_equals_policy_forward(source):
    policies = _constant_phase_policies(source)
    stacked = StackedMLP(policies)
    obs = th.rand((N_NODES, 11, *OBS.shape), generator=th.Generator().manual_seed(1))
    head = stacked.forward(obs).head_out
    assert head.shape == (N_NODES, 11, 2 * 2 + 4 * 3)
    for node, policy in enumerate(policies):
        with th.no_grad():
            flight = policy.action_net(policy.policy_net(obs[node]))
        assert th.equal(head[node, :, :4], flight)
        assert th.equal(head[node, :, 4:], policy.phase_vector_logits().detach().expand(11, -1))
