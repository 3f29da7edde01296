"""FedPolicy(phase_logits="constant" | "tied", phase_lr_scale=...): one learned phase vector with its own step size."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

import sagin_envs
from sb3_fed import FedPG
from sb3_fed.common.step_sizes import LR_SCALE, update_learning_rate
from sb3_fed.fedpg.policies import FedPolicy

OBS = spaces.Box(-1.0, 1.0, shape=(5,), dtype=np.float32)
M, C = 4, 3
HYBRID = spaces.Dict(
    {"flight": spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32), "ris": spaces.MultiDiscrete([C] * M)}
)
SMALL = dict(n_users=2, n_elements=M, phase_levels=C, horizon=3)


def _policy(**kwargs) -> FedPolicy:
    th.manual_seed(0)
    kwargs.setdefault("net_arch", [16, 8])
    kwargs.setdefault("phase_logits", "constant")
    return FedPolicy(OBS, HYBRID, lambda _: 1e-3, **kwargs)


def test_the_phases_are_one_vector_that_does_not_read_the_state():
    policy = _policy()
    assert tuple(policy.phase_logits.shape) == (M * C,)
    assert policy.action_net.out_features == 4  # the two Betas' parameters only
    obs = th.rand(7, 5, generator=th.Generator().manual_seed(1))
    with th.no_grad():
        probs = policy.get_distribution(obs).ris_dist.log_probs.exp()  # (7, M, C)
        policy.phase_logits.copy_(th.arange(M * C, dtype=th.float32))
        learned = policy.get_distribution(obs).ris_dist.log_probs.exp()
    # starts uniform, and every state gets the same phase distribution
    th.testing.assert_close(probs, th.full((7, M, C), 1.0 / C))
    th.testing.assert_close(learned, learned[:1].expand(7, -1, -1))
    assert not th.allclose(learned, probs)


def test_the_vector_is_in_the_heads_layer_and_gets_gradients():
    policy = _policy()
    groups = policy.layer_groups()
    assert "phase_logits" in groups[-1] and sum(len(g) for g in groups) == len(list(policy.parameters()))
    obs = th.rand(6, 5, generator=th.Generator().manual_seed(2))
    actions, _ = policy(obs)
    policy.log_prob(obs, actions).sum().backward()
    assert float(policy.phase_logits.grad.abs().max()) > 0
    # the hidden layers learn from the flight alone: the phases' log-likelihood does not reach them
    policy.zero_grad()
    policy.component_log_probs(obs, actions)[1].sum().backward()
    assert all(p.grad is None or float(p.grad.abs().max()) == 0 for p in policy.policy_net.parameters())


def test_own_step_size_is_a_multiple_that_survives_the_schedule():
    policy = _policy(phase_lr_scale=50.0)
    rates = [(group["lr"], group[LR_SCALE]) for group in policy.optimizer.param_groups]
    assert rates == [(1e-3, 1.0), (pytest.approx(5e-2), 50.0)]
    update_learning_rate(policy.optimizer, 2e-3)
    assert [group["lr"] for group in policy.optimizer.param_groups] == [2e-3, pytest.approx(0.1)]
    # Adam's first step is lr g / (|g| + eps): 50 times larger for the phases than at scale 1
    before = {name: p.detach().clone() for name, p in policy.named_parameters()}
    for p in policy.parameters():
        p.grad = th.ones_like(p)
    policy.optimizer.step()
    moved = {name: float((p.detach() - before[name]).abs().max()) for name, p in policy.named_parameters()}
    assert moved["phase_logits"] == pytest.approx(0.1, rel=1e-4)
    assert moved["action_net.bias"] == pytest.approx(2e-3, rel=1e-4)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            dict(phase_logits="per_element"),
            r"phase_logits must be one of \('state', 'constant', 'tied'\), got 'per_element'",
        ),
        (
            dict(phase_logits="constant", phase_lr_scale=0.0),
            "phase_lr_scale must be a finite number > 0, got 0.0",
        ),
        (
            dict(phase_logits="constant", phase_lr_scale=float("inf")),
            "phase_lr_scale must be a finite number > 0",
        ),
        (dict(phase_lr_scale=10.0), r"phase_lr_scale=10.0 needs phase_logits in \('constant', 'tied'\)"),
    ],
)
def test_bad_input_names_the_parameter(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FedPolicy(OBS, HYBRID, lambda _: 1e-3, **kwargs)


def test_constant_phases_need_the_hybrid_action():
    with pytest.raises(ValueError, match="phase_logits='constant' applies to the hybrid Dict action"):
        FedPolicy(OBS, spaces.Discrete(2), lambda _: 1e-3, phase_logits="constant")


def _model(source: str = "constant", element_lr_scale: float = 1.0, **kwargs) -> FedPG:
    policy_kwargs = dict(net_arch=[16, 8], phase_logits=source, phase_lr_scale=30.0)
    if element_lr_scale != 1.0:
        policy_kwargs["element_lr_scale"] = element_lr_scale
    return FedPG(
        "HybridMlpPolicy",
        sagin_envs.make_federation(2, seed=0, **SMALL),
        local_batch=4,
        master_batch=3,
        learning_rate=1e-3,
        policy_kwargs=policy_kwargs,
        seed=0,
        **kwargs,
    )


@pytest.mark.parametrize("source", ["constant", "tied"])
def test_fedpg_trains_the_vector_at_its_step_and_save_load_continues_exactly(source):
    model = _model(source, credit="factored")
    start = model.policy.phase_vector_logits().detach().clone()
    model.learn(total_traces=24)
    groups = model.policy.optimizer.param_groups
    assert [group["lr"] for group in groups] == [1e-3, pytest.approx(3e-2)]
    # a few Adam steps of about 3e-2 each: far beyond what the shared 1e-3 could move
    assert float((model.policy.phase_vector_logits().detach() - start).abs().max()) > 2e-2
    buffer = io.BytesIO()
    model.save(buffer)
    buffer.seek(0)
    loaded = FedPG.load(buffer, env=sagin_envs.make_federation(2, seed=0, **SMALL))
    assert loaded.policy.phase_logits_source == source and loaded.policy.phase_lr_scale == 30.0
    model.learn(total_traces=16, reset_num_timesteps=False)
    loaded.learn(total_traces=16, reset_num_timesteps=False)
    for x, y in zip(model.policy.parameters(), loaded.policy.parameters()):
        np.testing.assert_array_equal(x.detach().numpy(), y.detach().numpy())


@pytest.mark.parametrize("activation", [None, "sigmoid"])
def test_sampling_computes_the_constant_phases_once_and_draws_the_same(activation):
    from sb3_fed.node_sampling import node_generators, sample_actions
    from sb3_fed.stacked import StackedMLP

    kwargs = {} if activation is None else {"output_activation": activation}
    policies = [_policy(**kwargs) for _ in range(3)]
    with th.no_grad():
        for n, policy in enumerate(policies):  # different, non-uniform vectors per node
            policy.phase_logits.copy_(th.randn(M * C, generator=th.Generator().manual_seed(10 + n)))
    stacked = StackedMLP(policies)
    assert stacked.constant_phase_logits and "phase_logits" in stacked.constants
    obs = th.rand(3, 64, 5, generator=th.Generator().manual_seed(2))
    head = stacked.forward_into(obs, stacked.allocate(64))
    draws = []
    for constant in (False, True):
        generators = node_generators([5, 6, 7])
        draws.append(sample_actions(stacked.action_dist, head, generators, [0, 2], constant_logits=constant))
    # bit for bit: the shortcut changes the cost, not one draw nor one log-likelihood
    assert th.equal(draws[0][0], draws[1][0]) and th.equal(draws[0][1], draws[1][1])
    assert draws[0][0][1].abs().sum() == 0  # node 1 inactive
    assert len(set(draws[0][0][0, :, 2:].flatten().tolist())) == C  # every level drawn somewhere


@pytest.mark.parametrize("activation", [None, "sigmoid"])
def test_the_head_gradient_computes_the_constant_phases_once_and_gives_the_same(activation):
    from sb3_fed.stacked import StackedMLP, hybrid_head_gradient

    kwargs = {} if activation is None else {"output_activation": activation}
    policies = [_policy(**kwargs) for _ in range(2)]
    with th.no_grad():
        for n, policy in enumerate(policies):
            policy.phase_logits.copy_(th.randn(M * C, generator=th.Generator().manual_seed(20 + n)))
    stacked = StackedMLP(policies)
    n_traces, horizon = 4, 3
    obs = th.rand(2, n_traces * horizon, 5, generator=th.Generator().manual_seed(3))
    head = stacked.forward_into(obs, stacked.allocate(n_traces * horizon))
    g = th.Generator().manual_seed(4)
    flight = th.rand(2, n_traces, horizon, 2, generator=g) * 0.9 + 0.05
    ris = th.randint(0, C, (2, n_traces, horizon, M), generator=g).float()
    actions = th.cat([flight, ris], dim=-1)
    coef = th.randn(2, n_traces, horizon, generator=g)
    pair = th.randn(2, n_traces, horizon, generator=g)
    for coefficients in (lambda _: coef, lambda _: (coef, pair)):
        plain = hybrid_head_gradient(stacked.action_dist, head, actions, coefficients)
        once = hybrid_head_gradient(stacked.action_dist, head, actions, coefficients, constant_logits=True)
        assert th.equal(plain[0], once[0]) and th.equal(plain[1], once[1])


def test_tied_vector_is_a_shared_row_plus_each_elements_offsets():
    policy = _policy(phase_logits="tied", phase_lr_scale=20.0)
    assert tuple(policy.phase_logits.shape) == (M * C,) and tuple(policy.phase_shared_logits.shape) == (C,)
    assert {"phase_logits", "phase_shared_logits"} <= set(policy.layer_groups()[-1])
    # both take the phase vector's step size
    phase_group = policy.optimizer.param_groups[1]
    assert phase_group[LR_SCALE] == 20.0
    assert {id(p) for p in phase_group["params"]} == {id(policy.phase_logits), id(policy.phase_shared_logits)}
    obs = th.rand(5, 5, generator=th.Generator().manual_seed(3))
    with th.no_grad():
        th.testing.assert_close(
            policy.get_distribution(obs).ris_dist.log_probs.exp(), th.full((5, M, C), 1.0 / C)
        )  # starts uniform
        policy.phase_logits.copy_(th.arange(M * C, dtype=th.float32) / 10)
        policy.phase_shared_logits.copy_(th.tensor([1.0, -2.0, 0.5]))
        z = policy.phase_vector_logits().reshape(M, C)
        # z[m, l] = c[l] + b[m, l], by hand for element 2
        th.testing.assert_close(z[2], th.tensor([0.6 + 1.0, 0.7 - 2.0, 0.8 + 0.5]))
        logits = th.log_softmax(z, dim=-1).expand(5, -1, -1)
        th.testing.assert_close(policy.get_distribution(obs).ris_dist.log_probs, logits)
    # the shared row's gradient is the sum of the elements' gradients
    actions, _ = policy(obs)
    policy.log_prob(obs, actions).sum().backward()
    by_element = policy.phase_logits.grad.reshape(M, C).sum(dim=0)
    th.testing.assert_close(policy.phase_shared_logits.grad, by_element, rtol=1e-6, atol=1e-7)
    assert float(by_element.abs().max()) > 0


def test_a_shared_row_that_favours_one_level_makes_every_element_play_it():
    # the point of tying: one row moves all M elements (offsets at 0)
    policy = _policy(phase_logits="tied")
    with th.no_grad():
        policy.phase_shared_logits.copy_(th.tensor([0.0, 8.0, 0.0]))
        actions, _ = policy.predict(np.zeros(5, dtype=np.float32), deterministic=True)
    np.testing.assert_array_equal(actions["ris"], np.ones(M))


def test_element_offsets_take_their_own_multiple_of_the_phase_step():
    policy = _policy(phase_logits="tied", phase_lr_scale=20.0, element_lr_scale=0.1)
    groups = policy.optimizer.param_groups
    # the shared row keeps the phase step; the offsets get a third group at 0.1 x it
    assert [group[LR_SCALE] for group in groups] == [1.0, 20.0, pytest.approx(2.0)]
    assert [id(p) for p in groups[1]["params"]] == [id(policy.phase_shared_logits)]
    assert [id(p) for p in groups[2]["params"]] == [id(policy.phase_logits)]
    update_learning_rate(policy.optimizer, 2e-3)
    assert [group["lr"] for group in groups] == [2e-3, pytest.approx(4e-2), pytest.approx(4e-3)]
    # Adam's first step is lr g / (|g| + eps): the offsets move a tenth as far as the row
    before = {name: p.detach().clone() for name, p in policy.named_parameters()}
    for p in policy.parameters():
        p.grad = th.ones_like(p)
    policy.optimizer.step()
    moved = {name: float((p.detach() - before[name]).abs().max()) for name, p in policy.named_parameters()}
    assert moved["phase_shared_logits"] == pytest.approx(4e-2, rel=1e-4)
    assert moved["phase_logits"] == pytest.approx(4e-3, rel=1e-4)
    # at 1 (the default) the row and the offsets share one group, as saved models expect
    assert len(_policy(phase_logits="tied").optimizer.param_groups) == 2


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            dict(phase_logits="tied", element_lr_scale=0.0),
            "element_lr_scale must be a finite number > 0, got 0.0",
        ),
        (
            dict(phase_logits="tied", element_lr_scale=True),
            "element_lr_scale must be a finite number > 0, got True",
        ),
        (
            dict(phase_logits="constant", element_lr_scale=0.1),
            "element_lr_scale=0.1 needs phase_logits='tied' .* got phase_logits='constant'",
        ),
    ],
)
def test_element_scale_bad_input_names_the_parameter(kwargs, match):
    with pytest.raises(ValueError, match=match):
        _policy(**kwargs)


def test_fedpg_with_element_scale_saves_and_loads_it_and_continues_exactly():
    model = _model("tied", element_lr_scale=0.1)
    shared, offsets = (
        model.policy.phase_shared_logits.detach().clone(),
        model.policy.phase_logits.detach().clone(),
    )
    model.learn(total_traces=24)
    assert [group["lr"] for group in model.policy.optimizer.param_groups] == [
        1e-3,
        pytest.approx(3e-2),
        pytest.approx(3e-3),
    ]
    # a few Adam steps: the row moves by about 3e-2 each, the offsets by at most 3e-3 each
    row_moved = float((model.policy.phase_shared_logits.detach() - shared).abs().max())
    offsets_moved = float((model.policy.phase_logits.detach() - offsets).abs().max())
    assert row_moved > 2e-2 and offsets_moved < row_moved / 5
    assert all(len(p.optimizer.param_groups) == 3 for p in model.node_policies)
    buffer = io.BytesIO()
    model.save(buffer)
    buffer.seek(0)
    loaded = FedPG.load(buffer, env=sagin_envs.make_federation(2, seed=0, **SMALL))
    assert loaded.policy.element_lr_scale == 0.1
    model.learn(total_traces=16, reset_num_timesteps=False)
    loaded.learn(total_traces=16, reset_num_timesteps=False)
    for x, y in zip(model.policy.parameters(), loaded.policy.parameters()):
        np.testing.assert_array_equal(x.detach().numpy(), y.detach().numpy())
