"""Credit assignment (sb3_fed.credit): exact-gradient check on a small MDP, the env declaration, the API."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

import sagin_envs
from sagin_envs import FlattenHybridAction, FlattenHybridVectorAction, SAGINVectorEnv, action_dynamics
from sagin_envs.hotspot import ACTION_DYNAMICS
from sagin_envs.wrappers import DiscretizeHybridAction
from sb3_fed.credit import (
    FactoredCredit,
    JointCredit,
    dynamic_weights,
    make_credit,
    slot_baselined_rewards,
)
from sb3_fed.estimators import (
    gpomdp_surrogate,
    gpomdp_weights,
    importance_log_weights,
    importance_weights,
)
from sb3_fed.fedpg.policies import FedPolicy
from sb3_fed.rollout import TraceBatch, policy_log_probs

SMALL = {"n_elements": 4, "phase_levels": 4, "n_users": 2}
DECLARED = {"flight": "dynamic", "ris": "immediate"}

# --- a small MDP: 2 states, T = 3, action (c, b) --------------------------------------------
# c in {0, 1} is dynamic: the next state is c with probability 0.8, else 1 - c.
# b in {0, 1, 2} is immediate: it changes only r[t] = R[s, c, b].
N_STATES, N_DYN, N_IMM, HORIZON, GAMMA, STAY = 2, 2, 3, 3, 0.9, 0.8
REWARD = th.tensor([[[1.0, 0.0, 2.0], [0.5, 1.5, 0.0]], [[4.0, 2.0, 0.0], [3.0, 0.0, 5.0]]], dtype=th.float64)
# Monte Carlo tolerance: every coordinate of the sample mean within 4 standard errors.
N_SAMPLES, N_SE = 20_000, 4.0


def _policy_params(seed: int, scale: float = 1.0) -> tuple[th.Tensor, th.Tensor]:
    gen = th.Generator().manual_seed(seed)
    theta_d = scale * th.randn(N_STATES, N_DYN, generator=gen, dtype=th.float64)
    theta_i = scale * th.randn(N_STATES, N_IMM, generator=gen, dtype=th.float64)
    return theta_d, theta_i


def _exact_loss_gradient(theta_d: th.Tensor, theta_i: th.Tensor) -> th.Tensor:
    """-grad J, J = E[sum_t gamma^t r[t]], by enumerating every trajectory (s_0 = 0)."""
    theta_d = theta_d.clone().requires_grad_(True)
    theta_i = theta_i.clone().requires_grad_(True)
    # per step: c_t, b_t, then s_{t+1} (not needed after the last step)
    choices = [range(N_DYN), range(N_IMM), range(N_STATES)] * (HORIZON - 1) + [range(N_DYN), range(N_IMM)]
    paths = th.tensor(list(itertools.product(*choices)))
    log_pi_d, log_pi_i = th.log_softmax(theta_d, -1), th.log_softmax(theta_i, -1)
    state = th.zeros(len(paths), dtype=th.long)
    log_p = th.zeros(len(paths), dtype=th.float64)
    ret = th.zeros(len(paths), dtype=th.float64)
    for t in range(HORIZON):
        c, b = paths[:, 3 * t], paths[:, 3 * t + 1]
        log_p = log_p + log_pi_d[state, c] + log_pi_i[state, b]
        ret = ret + GAMMA**t * REWARD[state, c, b]
        if t < HORIZON - 1:
            nxt = paths[:, 3 * t + 2]
            log_p = log_p + th.where(nxt == c, th.tensor(STAY), th.tensor(1 - STAY)).log().double()
            state = nxt
    assert th.isclose(log_p.exp().sum(), th.tensor(1.0, dtype=th.float64))
    objective = (log_p.exp() * ret).sum()
    grad_d, grad_i = th.autograd.grad(objective, [theta_d, theta_i])
    return -th.cat([grad_d.flatten(), grad_i.flatten()])


def _sample(theta_d: th.Tensor, theta_i: th.Tensor, n: int, seed: int) -> dict[str, th.Tensor]:
    gen = th.Generator().manual_seed(seed)
    state = th.zeros(n, dtype=th.long)
    states, dyn, imm, rewards = [], [], [], []
    for _ in range(HORIZON):
        c = th.multinomial(th.softmax(theta_d[state], -1), 1, generator=gen).squeeze(-1)
        b = th.multinomial(th.softmax(theta_i[state], -1), 1, generator=gen).squeeze(-1)
        states.append(state)
        dyn.append(c)
        imm.append(b)
        rewards.append(REWARD[state, c, b])
        stay = th.rand(n, generator=gen, dtype=th.float64) < STAY
        state = th.where(stay, c, 1 - c)
    return {
        "states": th.stack(states, 1),
        "dyn": th.stack(dyn, 1),
        "imm": th.stack(imm, 1),
        "rewards": th.stack(rewards, 1),
        "mask": th.ones(n, HORIZON, dtype=th.bool),
    }


def _component_log_probs(theta_d: th.Tensor, theta_i: th.Tensor, batch: dict[str, th.Tensor]) -> th.Tensor:
    """(2, N, T) log-probs of (c, b); theta_* of shape (N, S, A) (one copy per trace) or (S, A)."""
    n = batch["states"].shape[0]
    rows = th.arange(n)[:, None]
    if theta_d.dim() == 2:
        theta_d, theta_i = theta_d.expand(n, -1, -1), theta_i.expand(n, -1, -1)
    log_d = th.log_softmax(theta_d[rows, batch["states"]], -1).gather(-1, batch["dyn"][..., None]).squeeze(-1)
    log_i = th.log_softmax(theta_i[rows, batch["states"]], -1).gather(-1, batch["imm"][..., None]).squeeze(-1)
    return th.stack([log_d, log_i])


def _per_trace_gradients(credit, theta_d, theta_i, batch, behaviour=None, mode="trajectory") -> th.Tensor:
    """Each trace's estimate g(tau_i) (loss gradient), shape (N, n_params), via one backward pass."""
    n = batch["states"].shape[0]
    copies_d = theta_d.expand(n, -1, -1).clone().requires_grad_(True)
    copies_i = theta_i.expand(n, -1, -1).clone().requires_grad_(True)
    log_probs = _component_log_probs(copies_d, copies_i, batch)
    if credit.n_components == 1:
        log_probs = log_probs.sum(0)
    weights = credit.weights(batch["rewards"], batch["mask"], GAMMA, normalize=False, discount_weighting=True)
    if behaviour is not None:
        behaviour_log_probs = _component_log_probs(*behaviour, batch)
        if credit.n_components == 1:
            behaviour_log_probs = behaviour_log_probs.sum(0)
        weights = weights * credit.importance_weights(
            log_probs.detach(), behaviour_log_probs, batch["mask"], mode, clip=None
        )
    credit.surrogate(log_probs, weights, batch["mask"]).sum().backward()
    return th.cat([copies_d.grad.reshape(n, -1), copies_i.grad.reshape(n, -1)], dim=1)


def _assert_unbiased(samples: th.Tensor, exact: th.Tensor, what: str) -> None:
    mean = samples.mean(0)
    se = samples.std(0) / np.sqrt(len(samples))
    assert bool((se > 0).all()), what
    z = ((mean - exact).abs() / se).max()
    assert z < N_SE, f"{what}: max |mean - exact| = {float(z):.2f} standard errors (tolerance {N_SE})"


N_DYN_PARAMS = N_STATES * N_DYN  # the first coordinates; the immediate component's follow


@pytest.fixture(scope="module")
def on_policy():
    theta = _policy_params(seed=3)
    batch = _sample(*theta, N_SAMPLES, seed=4)
    exact = _exact_loss_gradient(*theta)
    return theta, batch, exact


def test_factored_is_unbiased_and_has_less_variance(on_policy):
    theta, batch, exact = on_policy
    joint = _per_trace_gradients(JointCredit(), *theta, batch)
    factored = _per_trace_gradients(FactoredCredit({"c": "dynamic", "b": "immediate"}), *theta, batch)
    _assert_unbiased(joint, exact, "joint")
    _assert_unbiased(factored, exact, "factored")
    # The dynamic component's terms are the same; the immediate one loses the later rewards' noise.
    th.testing.assert_close(factored[:, :N_DYN_PARAMS], joint[:, :N_DYN_PARAMS])
    var_joint, var_factored = joint.var(0), factored.var(0)
    assert bool((var_factored[N_DYN_PARAMS:] < var_joint[N_DYN_PARAMS:]).all())
    # measured 0.61 on this MDP (0.24 on the immediate block); the bound leaves room for the sampling error of the variances
    assert float(var_factored.sum() / var_joint.sum()) < 0.8


@pytest.mark.parametrize("rule", ["joint", "factored"])
def test_trajectory_importance_weights_are_unbiased(rule):
    """The snapshot term sum_j w_j g(tau_j | theta_tilde) on traces of theta_m estimates g(theta_tilde)."""
    target = _policy_params(seed=3)
    offset = _policy_params(seed=5, scale=0.3)
    behaviour = (target[0] + offset[0], target[1] + offset[1])
    batch = _sample(*behaviour, N_SAMPLES, seed=6)
    credit = JointCredit() if rule == "joint" else FactoredCredit({"c": "dynamic", "b": "immediate"})
    samples = _per_trace_gradients(credit, *target, batch, behaviour=behaviour, mode="trajectory")
    _assert_unbiased(samples, _exact_loss_gradient(*target), f"{rule}, trajectory IW")


def test_per_step_importance_weight_of_the_immediate_term_is_unbiased():
    """prod_{k<t} rho^D_k * rho_t is exact for the immediate term, and beats the whole-trace weight."""
    target = _policy_params(seed=3)
    offset = _policy_params(seed=5, scale=0.3)
    behaviour = (target[0] + offset[0], target[1] + offset[1])
    batch = _sample(*behaviour, N_SAMPLES, seed=6)
    credit = FactoredCredit({"c": "dynamic", "b": "immediate"})
    per_step = _per_trace_gradients(credit, *target, batch, behaviour=behaviour, mode="per_step")
    whole = _per_trace_gradients(credit, *target, batch, behaviour=behaviour, mode="trajectory")
    exact = _exact_loss_gradient(*target)
    _assert_unbiased(per_step[:, N_DYN_PARAMS:], exact[N_DYN_PARAMS:], "factored immediate term, per-step IW")
    assert float(per_step[:, N_DYN_PARAMS:].var(0).sum()) < float(whole[:, N_DYN_PARAMS:].var(0).sum())


# --- the weights -----------------------------------------------------------------------------
def test_slot_baseline_equation():
    rewards = th.tensor([[1.0, 2.0, 3.0], [3.0, 2.0, 5.0]])
    out = slot_baselined_rewards(rewards, th.ones(2, 3, dtype=th.bool))
    # t = 0: mean 2, std 1; t = 1: equal rewards give 0; t = 2: mean 4, std 1
    expected = th.tensor([[-1.0, 0.0, -1.0], [1.0, 0.0, 1.0]])
    th.testing.assert_close(out, expected)


def test_slot_baseline_variable_lengths_and_one_trace():
    rewards = th.tensor([[1.0, 4.0, 7.0], [3.0, 2.0, 9.0], [5.0, 8.0, 9.0]])
    mask = th.tensor([[True, True, True], [True, True, False], [True, False, False]])
    out = slot_baselined_rewards(rewards, mask)
    std0 = np.sqrt(8.0 / 3.0)  # t = 0 over 1, 3, 5
    expected = th.tensor(
        [[-2 / std0, 1.0, 0.0], [0.0, -1.0, 0.0], [2 / std0, 0.0, 0.0]], dtype=th.float32
    )  # t = 1 over 4, 2 (padded 8 ignored); t = 2: one trace -> 0
    th.testing.assert_close(out, expected)
    assert bool((slot_baselined_rewards(rewards[:1], mask[:1]) == 0).all())  # B = 1


def test_joint_matches_the_paper_estimator():
    gen = th.Generator().manual_seed(0)
    rewards = th.rand(5, 7, generator=gen)
    mask = th.ones(5, 7, dtype=th.bool)
    mask[1, 4:] = False
    mask[3, 2:] = False
    log_probs = th.randn(5, 7, generator=gen)
    snapshot = log_probs + 0.1 * th.randn(5, 7, generator=gen)
    credit = JointCredit()
    weights = credit.weights(rewards, mask, 0.95)
    th.testing.assert_close(weights[0], gpomdp_weights(rewards, mask, 0.95))
    th.testing.assert_close(
        credit.surrogate(log_probs, weights, mask), gpomdp_surrogate(log_probs, weights[0], mask)
    )
    traj = importance_weights(importance_log_weights(snapshot, log_probs, mask, "trajectory"), 2.0)
    th.testing.assert_close(
        credit.importance_weights(snapshot, log_probs, mask, "trajectory", 2.0)[0], traj[:, None] * mask
    )
    step = importance_weights(importance_log_weights(snapshot, log_probs, mask, "per_step"), 2.0)
    th.testing.assert_close(
        credit.importance_weights(snapshot, log_probs, mask, "per_step", 2.0)[0], step * mask
    )


def test_factored_with_only_dynamic_components_is_joint():
    gen = th.Generator().manual_seed(1)
    rewards, log_probs = th.rand(4, 5, generator=gen), th.randn(2, 4, 5, generator=gen)
    mask = th.ones(4, 5, dtype=th.bool)
    factored = FactoredCredit({"a": "dynamic", "b": "dynamic"})
    joint = JointCredit()
    th.testing.assert_close(
        factored.surrogate(log_probs, factored.weights(rewards, mask, 0.9), mask),
        joint.surrogate(log_probs.sum(0), joint.weights(rewards, mask, 0.9), mask),
    )


def test_factored_surrogate_rejects_joint_log_probs():
    credit = FactoredCredit(DECLARED)
    mask = th.ones(3, 4, dtype=th.bool)
    weights = credit.weights(th.rand(3, 4), mask, 0.9)
    with pytest.raises(ValueError, match="log-likelihood of each of its 2 components"):
        credit.surrogate(th.zeros(3, 4), weights, mask)


# --- make_credit and the env declaration -----------------------------------------------------
def test_factored_on_cartpole_is_a_clear_error():
    with pytest.raises(ValueError, match=r"credit='factored'.*CartPole-v1 declares none.*action_dynamics"):
        make_credit("factored", gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="CartPole-v1 declares none"):
        make_credit("factored", "CartPole-v1")
    with pytest.raises(ValueError, match="declares none"):
        make_credit("factored", DummyVecEnv([lambda: gym.make("CartPole-v1")]))
    assert isinstance(make_credit("joint", gym.make("CartPole-v1")), JointCredit)


def test_make_credit_bad_input():
    with pytest.raises(
        ValueError,
        match=r"credit must be one of \('joint', 'factored', 'factored-slot'\), got 'per_component'",
    ):
        make_credit("per_component")
    with pytest.raises(ValueError, match="needs the env"):
        make_credit("factored")
    with pytest.raises(ValueError, match="needs a Dict action space"):
        make_credit("factored", FlattenHybridAction(gym.make("SAGIN-Hotspot-v0", **SMALL)))


class _BadDeclaration(gym.Env):
    action_space = gym.spaces.Dict({"a": gym.spaces.Discrete(2)})
    observation_space = gym.spaces.Discrete(1)
    action_dynamics = {"a": "sometimes"}


def test_bad_declaration_is_a_clear_error():
    with pytest.raises(ValueError, match=r"action_dynamics\['a'\] must be one of \('dynamic', 'immediate'\)"):
        action_dynamics(_BadDeclaration())


@pytest.mark.parametrize(
    "make",
    [
        lambda: gym.make("SAGIN-Hotspot-v0", **SMALL),
        lambda: gym.make_vec("SAGIN-Hotspot-v0", 2, vectorization_mode="vector_entry_point", **SMALL),
        lambda: gym.make_vec("SAGIN-Hotspot-v0", 2, vectorization_mode="sync", **SMALL),
        lambda: DummyVecEnv([lambda: gym.make("SAGIN-Hotspot-v0", **SMALL)]),
        lambda: "SAGIN-Hotspot-v0",
    ],
    ids=["make", "make_vec-native", "make_vec-sync", "sb3-dummy", "env-id"],
)
def test_make_credit_factored_on_sagin(make):
    credit = make_credit("factored", make())
    assert isinstance(credit, FactoredCredit)
    assert credit.components == ("flight", "ris")
    assert credit.kinds == ("dynamic", "immediate")


def test_declaration_survives_wrappers_and_federation():
    assert dict(ACTION_DYNAMICS) == DECLARED == SAGINVectorEnv.action_dynamics
    env = gym.make("SAGIN-Hotspot-v0", **SMALL)
    envs = [
        env,
        FlattenHybridAction(env),
        DiscretizeHybridAction(env),
        FlattenHybridVectorAction(SAGINVectorEnv(2, **SMALL)),
        gym.make_vec("SAGIN-Hotspot-v0", 2, vectorization_mode="vector_entry_point", **SMALL),
    ]
    fed = sagin_envs.make_federation(n_hotspots=2, seed=0, statistics_episodes=1, **SMALL)
    envs += [fed.make_env(1), fed.make_vec_env(1, 2), fed.make_virtual_env(), fed.make_virtual_vec_env(2)]
    for item in envs:
        assert action_dynamics(item) == DECLARED, item
    assert action_dynamics(gym.make("CartPole-v1")) is None
    assert action_dynamics(gym.make_vec("CartPole-v1", 2, vectorization_mode="sync")) is None
    declared = action_dynamics(env)
    declared["ris"] = "dynamic"  # a copy: the class attribute stays as it was
    assert action_dynamics(env) == DECLARED


# --- per-component log-likelihoods -------------------------------------------------------------
def _schedule(_: float) -> float:
    return 1e-3


def test_component_log_probs_of_the_hybrid_policy():
    env = gym.make("SAGIN-Hotspot-v0", **SMALL)
    th.manual_seed(0)
    policy = FedPolicy(env.observation_space, env.action_space, _schedule, net_arch=(16,))
    obs = th.rand(6, env.observation_space.shape[0]) * 2 - 1
    actions, log_prob = policy(obs)
    components = policy.component_log_probs(obs, actions)
    assert components.shape == (2, 6)
    th.testing.assert_close(components.sum(0), log_prob)
    th.testing.assert_close(components.sum(0), policy.log_prob(obs, actions))
    assert policy.action_dist.components == ("flight", "ris")

    # padded to (K, B, T) by the credit, rows summing to the joint log-likelihoods
    mask = th.tensor([[True, True, True], [True, True, False], [True, False, False]])
    traces = TraceBatch(
        observations=th.zeros(3, 3, obs.shape[1]).masked_scatter(mask[..., None], obs),
        actions=th.zeros(3, 3, actions.shape[1]).masked_scatter(mask[..., None], actions),
        rewards=th.rand(3, 3),
        mask=mask,
        log_probs=th.zeros(3, 3),
    )
    padded = make_credit("factored", env).log_probs(policy, traces)
    assert padded.shape == (2, 3, 3)
    th.testing.assert_close(padded.sum(0), policy_log_probs(policy, traces))
    assert bool((padded[:, ~mask] == 0).all())


def test_component_log_probs_of_a_plain_action():
    env = gym.make("CartPole-v1")
    policy = FedPolicy(env.observation_space, env.action_space, _schedule, net_arch=(8,))
    obs = th.rand(5, 4)
    actions, log_prob = policy(obs)
    components = policy.component_log_probs(obs, actions)
    assert components.shape == (1, 5)
    th.testing.assert_close(components[0], log_prob)


# --- the per-slot baseline of the dynamic components ('factored-slot') ------------------------
def test_dynamic_slot_baseline_equation():
    rewards = th.tensor([[1.0, 2.0, 4.0], [3.0, 0.0, 2.0]])
    mask = th.ones(2, 3, dtype=th.bool)
    # reward-to-go at gamma = 0.5: [[1 + 1 + 1, 2 + 2, 4], [3 + 0 + 0.5, 0 + 1, 2]] = [[3, 4, 4], [3.5, 1, 2]]
    # per slot: t = 0 mean 3.25 std 0.25, t = 1 mean 2.5 std 1.5, t = 2 mean 3 std 1
    expected = th.tensor([[-1.0, 1.0, 1.0], [1.0, -1.0, -1.0]])
    th.testing.assert_close(dynamic_weights(rewards, mask, 0.5, "slot"), expected)
    th.testing.assert_close(
        dynamic_weights(rewards, mask, 0.5, "trajectory"), gpomdp_weights(rewards, mask, 0.5)
    )
    # unnormalised, both are the raw reward-to-go
    th.testing.assert_close(
        dynamic_weights(rewards, mask, 0.5, "slot", normalize=False),
        th.tensor([[3.0, 4.0, 4.0], [3.5, 1.0, 2.0]]),
    )
    # discount weighting multiplies by gamma^t after the baseline
    th.testing.assert_close(
        dynamic_weights(rewards, mask, 0.5, "slot", discount_weighting=True),
        expected * th.tensor([1.0, 0.5, 0.25]),
    )
    with pytest.raises(ValueError, match=r"baseline must be one of \('trajectory', 'slot'\), got 'batch'"):
        dynamic_weights(rewards, mask, 0.5, "batch")


def test_factored_slot_credit_weights_both_components_per_slot():
    gen = th.Generator().manual_seed(2)
    rewards = th.rand(6, 5, generator=gen)
    mask = th.ones(6, 5, dtype=th.bool)
    mask[2, 3:] = False
    credit = FactoredCredit(DECLARED, dynamic_baseline="slot")
    assert credit.rule == "factored-slot" and "dynamic_baseline='slot'" in repr(credit)
    weights = credit.weights(rewards, mask, 0.9)
    th.testing.assert_close(weights[0], dynamic_weights(rewards, mask, 0.9, "slot"))
    th.testing.assert_close(weights[1], slot_baselined_rewards(rewards, mask))
    # the paper's A[t] for the flight under 'factored'; the phases' weights are the same
    plain = FactoredCredit(DECLARED).weights(rewards, mask, 0.9)
    th.testing.assert_close(plain[1], weights[1])
    assert not th.allclose(plain[0], weights[0])
    # every slot's flight weights are centred over the traces valid there
    th.testing.assert_close(th.where(mask, weights[0], 0.0).sum(0), th.zeros(5), atol=1e-5, rtol=0)
    with pytest.raises(ValueError, match=r"dynamic_baseline must be one of \('trajectory', 'slot'\)"):
        FactoredCredit(DECLARED, dynamic_baseline="episode")


def test_make_credit_factored_slot_on_sagin():
    credit = make_credit("factored-slot", gym.make("SAGIN-Hotspot-v0", **SMALL))
    assert isinstance(credit, FactoredCredit) and credit.dynamic_baseline == "slot"
    assert credit.components == ("flight", "ris")
    with pytest.raises(ValueError, match=r"credit='factored-slot'.*CartPole-v1 declares none"):
        make_credit("factored-slot", "CartPole-v1")
