"""Tests of sb3_fed.common.hybrid_policy: HybridActorCriticPolicy with stock PPO, A2C and TRPO.

A reduced SAGIN env (K = 5 users, M = 16 elements, C = 8 levels) behind FlattenHybridAction
and small nets keep the module to a few seconds.
"""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from sb3_contrib import TRPO
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.distributions import kl_divergence

import sagin_envs  # noqa: F401  (registers SAGIN-Hotspot-v0)
from sagin_envs.wrappers import FlattenHybridAction, phase_index, phase_value
from sb3_fed.common import BoxHybridDistribution, HybridActorCriticPolicy, HybridTorchDistribution
from sb3_fed.distributions import HybridDistribution

N_USERS, M, C = 5, 16, 8
# passed as copies: A2C writes its RMSprop into the policy_kwargs it is given
POLICY_KWARGS = {"phase_levels": C, "net_arch": [32, 32]}


def make_env() -> FlattenHybridAction:
    return FlattenHybridAction(gym.make("SAGIN-Hotspot-v0", n_users=N_USERS, n_elements=M, phase_levels=C))


def constant_lr(_: float) -> float:
    return 3e-4


@pytest.fixture
def env() -> FlattenHybridAction:
    return make_env()


@pytest.fixture
def policy(env) -> HybridActorCriticPolicy:
    th.manual_seed(0)
    policy = HybridActorCriticPolicy(env.observation_space, env.action_space, constant_lr, **POLICY_KWARGS)
    # Larger head weights than ortho init's 0.01 gain, so that the distributions are far from uniform.
    with th.no_grad():
        policy.action_net.weight.normal_(0.0, 0.5)
    return policy


def observations(env: gym.Env, n: int, seed: int = 0) -> th.Tensor:
    env.observation_space.seed(seed)
    return th.as_tensor(np.stack([env.observation_space.sample() for _ in range(n)]))


def random_index_actions(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    flight = rng.uniform(0.0, 1.0, size=(n, 2))
    return np.concatenate([flight, rng.integers(0, C, size=(n, M))], axis=1).astype(np.float32)


def to_box(index_actions: np.ndarray) -> np.ndarray:
    return np.concatenate(
        [index_actions[:, :2], phase_value(index_actions[:, 2:].astype(np.int64), C)], axis=1
    )


def reference_distribution(policy: HybridActorCriticPolicy, obs: th.Tensor) -> HybridDistribution:
    """Our index-representation HybridDistribution on the policy's own head output."""
    features = policy.extract_features(obs)
    latent_pi = policy.mlp_extractor.forward_actor(features)
    return HybridDistribution(2, M, C).proba_distribution(policy.action_net(latent_pi))


def on_grid(box_actions: np.ndarray) -> bool:
    """Whether every phase value is exactly (bit for bit) a grid value of the wrapper."""
    values = np.asarray(box_actions)[..., 2:]
    return values.dtype == np.float32 and np.array_equal(phase_value(phase_index(values, C), C), values)


# --- log-likelihoods: Box representation == index representation ---------------------------


def test_log_prob_of_box_actions_equals_index_log_prob(env, policy):
    obs = observations(env, 64)
    index_actions = random_index_actions(64)
    box_actions = th.as_tensor(to_box(index_actions))
    with th.no_grad():
        expected = reference_distribution(policy, obs)
        expected_log_prob = expected.log_prob(th.as_tensor(index_actions))
        _, log_prob, entropy = policy.evaluate_actions(obs, box_actions)
        dist_log_prob = policy.get_distribution(obs).log_prob(box_actions)
    assert log_prob.dtype == th.float32 and log_prob.shape == (64,)
    th.testing.assert_close(log_prob, expected_log_prob, rtol=0, atol=1e-5)
    th.testing.assert_close(dist_log_prob, expected_log_prob, rtol=0, atol=1e-5)
    th.testing.assert_close(entropy, expected.entropy(), rtol=0, atol=1e-5)
    # Far from uniform, so that a wrong index would show.
    assert (expected_log_prob - expected.flight_dist.log_prob(th.as_tensor(index_actions[:, :2]))).std() > 0.5


def test_forward_actions_are_box_actions_with_their_log_prob(env, policy):
    obs = observations(env, 32)
    with th.no_grad():
        actions, values, log_prob = policy(obs)
        expected = reference_distribution(policy, obs)
        distribution = policy.action_dist
        indices = distribution.to_indices(actions)
    assert actions.shape == (32, 2 + M) and actions.dtype == th.float32 and values.shape == (32, 1)
    assert on_grid(actions.numpy()) and actions.min() >= 0.0 and actions.max() <= 1.0
    th.testing.assert_close(distribution.to_box(indices), actions, rtol=0, atol=0)
    th.testing.assert_close(log_prob, expected.log_prob(indices), rtol=0, atol=1e-5)


def test_phase_rounding_matches_the_wrapper():
    distribution = BoxHybridDistribution(2, M, C)
    grid = th.arange(C).repeat(4, 1)
    values = distribution.phase_values(grid)
    np.testing.assert_array_equal(values.numpy(), phase_value(grid.numpy(), C))  # bit-equal grid values
    np.testing.assert_array_equal(distribution.phase_indices(values).numpy(), grid.numpy())
    off_grid = th.rand(256, M, generator=th.Generator().manual_seed(0))
    np.testing.assert_array_equal(
        distribution.phase_indices(off_grid).numpy(), phase_index(off_grid.numpy(), C)
    )
    # Slightly outside [0, 1] (SB3 clips before the wrapper sees it): the nearest end level.
    np.testing.assert_array_equal(distribution.phase_indices(th.tensor([[-0.2, 1.3]])).numpy(), [[0, C - 1]])


@pytest.mark.parametrize("levels", [2, 50, 256])
def test_grid_round_trip_is_exact(levels):
    distribution = BoxHybridDistribution(2, levels, levels)
    indices = th.arange(levels).unsqueeze(0)
    np.testing.assert_array_equal(distribution.phase_indices(distribution.phase_values(indices)), indices)


# --- predict and the wrapped env -------------------------------------------------------------


@pytest.mark.parametrize("deterministic", [False, True])
def test_predict_gives_grid_actions_the_env_accepts(env, policy, deterministic):
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        action, _ = policy.predict(obs, deterministic=deterministic)
        assert action.shape == (2 + M,) and action.dtype == np.float32
        assert on_grid(action) and env.action_space.contains(action)
        np.testing.assert_array_equal(env.reverse_action(env.action(action)), action)
        obs, reward, *_ = env.step(action)
        assert np.isfinite(reward)
    batch, _ = policy.predict(np.stack([obs, obs]), deterministic=deterministic)
    assert batch.shape == (2, 2 + M) and on_grid(batch)


def test_deterministic_predict_is_the_mode(env, policy):
    obs, _ = env.reset(seed=1)
    first, _ = policy.predict(obs, deterministic=True)
    second, _ = policy.predict(obs, deterministic=True)
    np.testing.assert_array_equal(first, second)
    with th.no_grad():
        mode = reference_distribution(policy, th.as_tensor(obs[None])).mode()[0].numpy()
    np.testing.assert_allclose(first[:2], mode[:2], atol=1e-6)
    np.testing.assert_array_equal(phase_index(first[2:], C), mode[2:].astype(np.int64))


# --- network layout ---------------------------------------------------------------------------


def test_head_layout_and_net_arch(env):
    policy = HybridActorCriticPolicy(
        env.observation_space,
        env.action_space,
        constant_lr,
        phase_levels=C,
        net_arch=dict(pi=[48, 24], vf=[16]),
        share_features_extractor=False,
    )
    assert policy.action_net.out_features == 2 * 2 + M * C and policy.action_net.in_features == 24
    assert policy.value_net.in_features == 16
    assert not hasattr(policy, "log_std") and isinstance(policy.action_dist, BoxHybridDistribution)
    assert all(param.dtype == th.float32 for param in policy.parameters())
    obs = observations(env, 4)
    values, log_prob, entropy = policy.evaluate_actions(obs, policy(obs)[0])
    assert values.shape == (4, 1) and log_prob.shape == entropy.shape == (4,)


def test_ortho_init_matches_sb3_gains(env):
    th.manual_seed(0)
    policy = HybridActorCriticPolicy(env.observation_space, env.action_space, constant_lr, phase_levels=C)
    # Orthogonal init with gain g gives rows (or columns) of norm g.
    head = policy.action_net.weight.detach()
    assert th.allclose(head.norm(dim=1), th.full((head.shape[0],), 0.01), atol=1e-4) or th.allclose(
        head.norm(dim=0), th.full((head.shape[1],), 0.01), atol=1e-4
    )
    assert th.all(policy.action_net.bias == 0) and th.allclose(policy.value_net.weight.norm(), th.tensor(1.0))


# --- stock algorithms ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("algo", "kwargs"),
    [(PPO, {"n_steps": 32, "batch_size": 16, "n_epochs": 2}), (A2C, {"n_steps": 8})],
    ids=["PPO", "A2C"],
)
def test_stock_algorithm_learns_with_the_policy(env, algo, kwargs):
    model = algo(
        HybridActorCriticPolicy, env, policy_kwargs=dict(POLICY_KWARGS), seed=0, device="cpu", **kwargs
    )
    before = [param.detach().clone() for param in model.policy.parameters()]
    model.learn(2 * kwargs["n_steps"])
    stored = model.rollout_buffer.actions.reshape(-1, 2 + M)
    assert on_grid(stored) and stored.min() >= 0.0 and stored.max() <= 1.0
    after = list(model.policy.parameters())
    assert all(th.isfinite(param).all() for param in after)
    assert any(not th.equal(old, new) for old, new in zip(before, after, strict=True))
    # What PPO/A2C stored as old log-probs is what the policy gives the stored actions.
    assert np.isfinite(model.rollout_buffer.log_probs).all()


def test_rollout_log_probs_match_evaluate_actions(env):
    model = PPO(
        HybridActorCriticPolicy,
        env,
        n_steps=16,
        batch_size=16,
        policy_kwargs=dict(POLICY_KWARGS),
        seed=0,
        device="cpu",
    )
    model.learn(16)  # collects one rollout with the untrained policy, then trains: collect again
    callback = CallbackList([])
    callback.init_callback(model)
    model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=16)
    buffer = model.rollout_buffer
    with th.no_grad():
        _, log_prob, _ = model.policy.evaluate_actions(
            th.as_tensor(buffer.observations.reshape(16, -1)), th.as_tensor(buffer.actions.reshape(16, -1))
        )
    np.testing.assert_allclose(log_prob.numpy(), buffer.log_probs.reshape(-1), atol=1e-5)


def test_trpo_runs_with_the_product_kl(env):
    model = TRPO(
        HybridActorCriticPolicy,
        env,
        n_steps=32,
        batch_size=32,
        policy_kwargs=dict(POLICY_KWARGS),
        seed=0,
        device="cpu",
    )
    before = [param.detach().clone() for param in model.policy.action_net.parameters()]
    model.learn(64)
    assert model.logger.name_to_value["train/kl_divergence_loss"] >= 0.0
    assert any(
        not th.equal(old, new) for old, new in zip(before, model.policy.action_net.parameters(), strict=True)
    )


def test_kl_is_the_sum_of_the_parts_and_copies_keep_old_parameters(env, policy):
    obs_p, obs_q = observations(env, 8, seed=0), observations(env, 8, seed=1)
    with th.no_grad():
        p = copy.copy(policy.get_distribution(obs_p))
        q = policy.get_distribution(obs_q)
        assert isinstance(p.distribution, HybridTorchDistribution) and p.distribution is not q.distribution
        ref_p, ref_q = reference_distribution(policy, obs_p), reference_distribution(policy, obs_q)
        flight_kl = th.distributions.kl_divergence(
            ref_p.flight_dist.distribution, ref_q.flight_dist.distribution
        )
        probs_p = ref_p.ris_dist.probs
        ris_kl = (probs_p * (probs_p.log() - ref_q.ris_dist.probs.log())).sum(dim=(-2, -1))
        th.testing.assert_close(kl_divergence(p, q), flight_kl.sum(-1) + ris_kl, rtol=1e-4, atol=1e-5)
        th.testing.assert_close(kl_divergence(q, q), th.zeros(8), rtol=0, atol=1e-5)
        th.testing.assert_close(p.distribution.entropy(), ref_p.entropy(), rtol=0, atol=1e-5)
        # The copy still evaluates the policy at obs_p, although q re-parametrised the original.
        box = th.as_tensor(to_box(random_index_actions(8)))
        th.testing.assert_close(p.log_prob(box), ref_p.log_prob(p.to_indices(box)), rtol=0, atol=1e-5)
        assert p.ris_dist is not q.ris_dist


# --- save / load --------------------------------------------------------------------------------


def test_save_load_round_trip_gives_equal_predictions(env, tmp_path):
    model = PPO(
        HybridActorCriticPolicy,
        env,
        n_steps=16,
        batch_size=16,
        policy_kwargs={**POLICY_KWARGS, "output_activation": "sigmoid"},
        seed=0,
        device="cpu",
    )
    model.learn(16)
    model.save(tmp_path / "model")
    loaded = PPO.load(tmp_path / "model", env=make_env(), device="cpu")
    assert isinstance(loaded.policy, HybridActorCriticPolicy)
    assert (loaded.policy.phase_levels, loaded.policy.output_activation) == (C, "sigmoid")
    obs = observations(env, 8).numpy()
    np.testing.assert_array_equal(
        loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0]
    )
    loaded.learn(16)  # and it keeps training

    model.policy.save(tmp_path / "policy")
    policy = HybridActorCriticPolicy.load(tmp_path / "policy", device="cpu")
    np.testing.assert_array_equal(
        policy.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0]
    )


# --- a learned phase vector (phase_logits="constant" / "tied") ---------------------------------


@pytest.mark.parametrize("source", ["constant", "tied"])
def test_a_phase_vector_gives_every_state_the_same_phases(env, source):
    th.manual_seed(0)
    policy = HybridActorCriticPolicy(
        env.observation_space, env.action_space, constant_lr, **POLICY_KWARGS, phase_logits=source
    )
    assert policy.action_net.out_features == 2 * 2  # the head gives the Betas only
    assert policy.phase_logits.shape == (M * C,)
    assert (policy.phase_shared_logits is not None) == (source == "tied")
    with th.no_grad():
        policy.phase_logits.normal_(0.0, 1.0)
        if source == "tied":
            policy.phase_shared_logits.normal_(0.0, 1.0)
    obs = observations(env, 6)
    dist = policy.get_distribution(obs)
    log_probs = dist.ris_dist.log_probs
    expected = policy.phase_vector_logits().reshape(M, C).log_softmax(-1)
    for row in log_probs:  # the same phase distribution in every state, from the vector
        th.testing.assert_close(row, expected, rtol=0, atol=1e-6)
    if source == "tied":
        th.testing.assert_close(
            policy.phase_vector_logits().reshape(M, C),
            policy.phase_logits.reshape(M, C) + policy.phase_shared_logits,
        )
    # the flight still reads the state
    flight = dist.flight_dist.distribution.concentration1
    assert not th.allclose(flight[0], flight[1])


def test_the_phase_step_multiple_scales_adams_step_on_the_logits(env):
    """z = s * stored vector: one Adam step moves z about s times as far as s = 1 does."""
    moves = {}
    for scale in (1.0, 40.0):
        th.manual_seed(0)
        policy = HybridActorCriticPolicy(
            env.observation_space,
            env.action_space,
            constant_lr,
            **POLICY_KWARGS,
            phase_logits="tied",
            phase_lr_scale=scale,
        )
        obs = observations(env, 8)
        actions = th.as_tensor(to_box(random_index_actions(8)))
        before = policy.phase_vector_logits().detach().clone()
        policy.optimizer.zero_grad()
        _, log_prob, _ = policy.evaluate_actions(obs, actions)
        (-log_prob.mean()).backward()
        policy.optimizer.step()
        moves[scale] = policy.phase_vector_logits().detach() - before
    assert moves[1.0].abs().max() > 0
    # Adam's first step is lr g / (|g| + eps) per stored entry, about lr sign(g): z moves s times as
    # far, up to SB3's eps of 1e-5 beside gradients of about 1e-3 (1 % of the largest move)
    largest = moves[40.0].abs().max()
    assert th.isclose(largest, th.tensor(40.0 * 2 * 3e-4), rtol=0.02)  # row and offset, each lr
    assert (moves[40.0] - 40.0 * moves[1.0]).abs().max() <= 0.02 * largest


def test_a_phase_vector_learns_with_ppo_and_round_trips(env, tmp_path):
    kwargs = {**POLICY_KWARGS, "phase_logits": "tied", "phase_lr_scale": 30.0}
    model = PPO(
        HybridActorCriticPolicy, env, n_steps=16, batch_size=16, policy_kwargs=kwargs, seed=0, device="cpu"
    )
    model.learn(32)
    assert model.policy.phase_shared_logits.abs().max() > 0  # PPO moved the vector
    model.save(tmp_path / "model")
    loaded = PPO.load(tmp_path / "model", env=make_env(), device="cpu")
    assert (loaded.policy.phase_logits_source, loaded.policy.phase_lr_scale) == ("tied", 30.0)
    obs = observations(env, 8).numpy()
    np.testing.assert_array_equal(
        loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0]
    )


def test_the_state_logits_build_the_same_policy_as_before(env):
    """The default builds the head as before the option, drawing the same initial weights."""
    th.manual_seed(0)
    default = HybridActorCriticPolicy(env.observation_space, env.action_space, constant_lr, **POLICY_KWARGS)
    th.manual_seed(0)
    state = HybridActorCriticPolicy(
        env.observation_space, env.action_space, constant_lr, **POLICY_KWARGS, phase_logits="state"
    )
    assert default.phase_logits is None and [n for n, _ in default.named_parameters()] == [
        n for n, _ in state.named_parameters()
    ]
    for a, b in zip(default.parameters(), state.parameters(), strict=True):
        assert th.equal(a, b)


# --- bad arguments ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"phase_levels": None}, "phase_levels is required"),
        ({"phase_levels": 1}, "phase_levels must be an integer >= 2"),
        ({"phase_levels": 2.0}, "phase_levels must be an integer >= 2"),
        ({"phase_levels": True}, "phase_levels must be an integer >= 2"),
        ({"flight_dim": 0}, "flight_dim must be an integer >= 1"),
        ({"flight_dim": 2 + M}, "action_space must be .* at least"),
        ({"use_sde": True}, "use_sde"),
        ({"output_activation": "relu"}, "output_activation"),
        ({"phase_logits": "per_user"}, "phase_logits must be one of"),
        ({"phase_lr_scale": 0.0}, "phase_lr_scale must be a finite number > 0"),
        ({"phase_lr_scale": 10.0}, "phase_lr_scale=10.0 needs phase_logits in"),
    ],
)
def test_bad_kwargs_raise(env, kwargs, match):
    with pytest.raises(ValueError, match=match):
        HybridActorCriticPolicy(
            env.observation_space, env.action_space, constant_lr, **{"phase_levels": C, **kwargs}
        )


@pytest.mark.parametrize(
    ("action_space", "match"),
    [
        (spaces.Box(-1.0, 1.0, (2 + M,), np.float32), "bounds"),
        (spaces.Box(0.0, 1.0, (2,), np.float32), "at least 3"),
        (spaces.Box(0.0, 1.0, (2, M), np.float32), "1-D"),
        (spaces.Box(0, 1, (2 + M,), np.int64), "float dtype"),
        (spaces.MultiDiscrete([C] * M), "action_space must be"),
    ],
)
def test_bad_action_space_raises(env, action_space, match):
    with pytest.raises(ValueError, match=match):
        HybridActorCriticPolicy(env.observation_space, action_space, constant_lr, phase_levels=C)


def test_algorithm_without_phase_levels_raises(env):
    with pytest.raises(ValueError, match="phase_levels is required"):
        PPO(HybridActorCriticPolicy, env)
