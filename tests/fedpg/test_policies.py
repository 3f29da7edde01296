"""Tests of sb3_fed.fedpg.policies: FedPolicy, HybridMlpPolicy and the layer partition."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn
from toy_envs import ToyHybridEnv

from sb3_fed.distributions import HybridDistribution
from sb3_fed.fedpg.policies import FedPolicy, HybridMlpPolicy, MlpPolicy, policy_aliases

M, C, OBS_DIM = 120, 50, 56


def constant_lr(_: float) -> float:
    return 3e-4


@pytest.fixture
def hybrid_policy(hotspot_observation_space, hybrid_action_space) -> FedPolicy:
    th.manual_seed(0)
    return FedPolicy(hotspot_observation_space, hybrid_action_space, constant_lr)


def hotspot_obs(batch: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(batch, OBS_DIM)).astype(np.float32)


# --- the toy env ---------------------------------------------------------------------------


def test_toy_env_passes_check_env():
    with pytest.warns(UserWarning, match="render"):
        check_env(ToyHybridEnv())


def test_toy_env_reward_rewards_the_target_and_truncates():
    env = ToyHybridEnv()
    obs, _ = env.reset(seed=3)
    best = {"flight": env.target_flight(obs).astype(np.float32), "ris": np.full(3, env.target_level(obs))}
    obs, reward, terminated, truncated, info = env.step(best)
    assert reward == pytest.approx(2.0, abs=1e-6) and info["ris_hits"] == 1.0
    assert not terminated and not truncated
    far_flight = (env.target_flight(obs) < 0.5).astype(np.float32)
    wrong_level = np.full(3, (env.target_level(obs) + 1) % env.n_levels)
    _, reward, _, truncated, info = env.step({"flight": far_flight, "ris": wrong_level})
    assert reward < 0.5 and info["ris_hits"] == 0.0 and not truncated
    truncations = [env.step(env.action_space.sample())[3] for _ in range(3)]
    assert truncations == [False, False, True]


# --- shapes and spaces ---------------------------------------------------------------------


def test_hybrid_forward_shapes(hybrid_policy):
    obs = th.as_tensor(hotspot_obs(8))
    actions, log_prob = hybrid_policy(obs)
    assert actions.shape == (8, 2 + M) and actions.dtype == th.float32
    assert log_prob.shape == (8,) and log_prob.dtype == th.float32
    assert th.allclose(hybrid_policy.log_prob(obs, actions), log_prob, atol=1e-4)
    assert hybrid_policy.entropy(obs).shape == (8,)
    log_prob_2, entropy = hybrid_policy.evaluate_actions(obs, actions)
    assert th.allclose(log_prob_2, log_prob, atol=1e-4)
    assert th.allclose(entropy, hybrid_policy.entropy(obs))
    assert isinstance(hybrid_policy.get_distribution(obs), HybridDistribution)
    assert hybrid_policy.action_net.out_features == 4 + M * C


def test_hybrid_predict_returns_env_dict(hybrid_policy, hybrid_action_space):
    obs = hotspot_obs(3)
    single, state = hybrid_policy.predict(obs[0])
    assert state is None
    assert single["flight"].shape == (2,) and single["flight"].dtype == np.float32
    assert single["ris"].shape == (M,) and single["ris"].dtype == np.int64
    assert hybrid_action_space.contains(single)

    batched, _ = hybrid_policy.predict(obs, deterministic=True)
    assert batched["flight"].shape == (3, 2) and batched["ris"].shape == (3, M)
    assert all(hybrid_action_space.contains({k: v[i] for k, v in batched.items()}) for i in range(3))
    again, _ = hybrid_policy.predict(obs, deterministic=True)
    np.testing.assert_array_equal(again["ris"], batched["ris"])
    np.testing.assert_array_equal(again["flight"], batched["flight"])

    with pytest.raises(ValueError, match="tuple"):
        hybrid_policy.predict((obs[0], {}))


def test_predict_drives_toy_env():
    env = ToyHybridEnv()
    policy = HybridMlpPolicy(env.observation_space, env.action_space, constant_lr, net_arch=(32,))
    obs, _ = env.reset(seed=0)
    for _ in range(env.horizon):
        action, _ = policy.predict(obs)
        assert env.action_space.contains(action)
        obs, reward, _, truncated, _ = env.step(action)
        assert 0.0 <= reward <= 2.0
    assert truncated


def test_box_policy_pendulum():
    env = gym.make("Pendulum-v1")
    policy = MlpPolicy(env.observation_space, env.action_space, constant_lr, net_arch=(64, 64))
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs)
    assert action.shape == (1,) and env.action_space.contains(action)
    actions, log_prob = policy(th.as_tensor(np.stack([obs] * 5)))
    assert actions.shape == (5, 1) and log_prob.shape == (5,)
    assert th.allclose(policy.log_prob(th.as_tensor(np.stack([obs] * 5)), actions), log_prob)

    # Gaussian samples outside the bounds are clipped, as in SB3.
    with th.no_grad():
        policy.log_std.fill_(3.0)
    many, _ = policy.predict(np.stack([obs] * 200))
    assert many.shape == (200, 1)
    assert many.min() == pytest.approx(-2.0) and many.max() == pytest.approx(2.0)


def test_discrete_policy_cartpole():
    env = gym.make("CartPole-v1")
    policy = FedPolicy(env.observation_space, env.action_space, constant_lr, net_arch=(64, 64))
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs)
    assert action.shape == () and env.action_space.contains(int(action))
    batch = th.as_tensor(np.stack([obs] * 6))
    actions, log_prob = policy(batch)
    assert actions.shape == (6,) and log_prob.shape == (6,)
    # Rollout buffers store Discrete actions as (batch, 1) floats.
    assert th.allclose(policy.log_prob(batch, actions.float().reshape(6, 1)), log_prob)
    assert th.allclose(log_prob.exp(), th.full((6,), 0.5), atol=0.01)  # near-uniform at init


def test_multidiscrete_policy():
    obs_space = spaces.Box(-1.0, 1.0, (5,), np.float32)
    action_space = spaces.MultiDiscrete([3, 4, 5])
    policy = FedPolicy(obs_space, action_space, constant_lr, net_arch=(16,))
    action, _ = policy.predict(obs_space.sample())
    assert action.shape == (3,) and action_space.contains(action)
    batched, _ = policy.predict(np.zeros((4, 5), np.float32))
    assert batched.shape == (4, 3)
    actions, log_prob = policy(th.zeros(4, 5))
    assert actions.shape == (4, 3) and log_prob.shape == (4,)


# --- gradients, init, optimizer ------------------------------------------------------------


def test_log_prob_gradient_reaches_every_parameter(hybrid_policy):
    obs = th.as_tensor(hotspot_obs(16))
    with th.no_grad():
        actions, _ = hybrid_policy(obs)
    hybrid_policy.log_prob(obs, actions).sum().backward()
    for name, param in hybrid_policy.named_parameters():
        assert param.grad is not None and th.all(th.isfinite(param.grad)), name
        assert param.grad.abs().sum() > 0, name


def test_box_gradient_reaches_log_std():
    env = gym.make("Pendulum-v1")
    policy = FedPolicy(env.observation_space, env.action_space, constant_lr, net_arch=(8,))
    obs = th.randn(4, 3)
    policy.log_prob(obs, th.rand(4, 1)).sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in policy.parameters())


def test_orthogonal_init(hybrid_policy, hotspot_observation_space, hybrid_action_space):
    first = hybrid_policy.policy_net[0].weight.detach().double()  # (1024, 56): orthonormal columns
    assert th.allclose(first.T @ first, 2.0 * th.eye(OBS_DIM, dtype=th.float64), atol=1e-4)
    head = hybrid_policy.action_net.weight.detach().double()  # (6004, 256)
    assert th.allclose(head.T @ head, 1e-4 * th.eye(256, dtype=th.float64), atol=1e-8)
    assert all(th.all(m.bias == 0) for m in hybrid_policy.modules() if isinstance(m, nn.Linear))
    plain = FedPolicy(
        hotspot_observation_space, hybrid_action_space, constant_lr, net_arch=(64,), ortho_init=False
    )
    assert plain.action_net.weight.abs().max() > 0.01


def test_optimizer_is_built_like_sb3(hybrid_policy):
    optimizer = hybrid_policy.optimizer
    assert isinstance(optimizer, th.optim.Adam)
    assert optimizer.param_groups[0]["lr"] == pytest.approx(3e-4)
    assert optimizer.param_groups[0]["eps"] == pytest.approx(1e-5)
    optimized = {id(p) for group in optimizer.param_groups for p in group["params"]}
    assert optimized == {id(p) for p in hybrid_policy.parameters()}


# --- layer partition -----------------------------------------------------------------------


def assert_partition(policy: FedPolicy) -> list[list[str]]:
    groups = policy.layer_groups()
    names = [name for group in groups for name in group]
    assert len(groups) == policy.n_layers
    assert sorted(names) == sorted(name for name, _ in policy.named_parameters())
    assert len(names) == len(set(names))  # exactly one group per parameter
    assert all(groups), "every layer has parameters"
    return groups


def test_layer_groups_partition_hybrid(hybrid_policy):
    groups = assert_partition(hybrid_policy)
    assert hybrid_policy.n_layers == 4
    assert groups == [
        ["policy_net.0.weight", "policy_net.0.bias"],
        ["policy_net.2.weight", "policy_net.2.bias"],
        ["policy_net.4.weight", "policy_net.4.bias"],
        ["action_net.weight", "action_net.bias"],
    ]
    params = hybrid_policy.layer_parameters()
    assert [tuple(group[0].shape) for group in params] == [
        (1024, OBS_DIM),
        (512, 1024),
        (256, 512),
        (4 + M * C, 256),
    ]


def test_layer_groups_box_puts_log_std_in_heads():
    env = gym.make("Pendulum-v1")
    policy = FedPolicy(env.observation_space, env.action_space, constant_lr, net_arch=(32, 16))
    groups = assert_partition(policy)
    assert len(groups) == 3
    assert sorted(groups[-1]) == ["action_net.bias", "action_net.weight", "log_std"]


class LinearExtractor(BaseFeaturesExtractor):
    def __init__(self, observation_space: spaces.Box, features_dim: int = 12):
        super().__init__(observation_space, features_dim)
        self.linear = nn.Linear(int(np.prod(observation_space.shape)), features_dim)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return th.relu(self.linear(observations))


def test_layer_groups_features_extractor_joins_first_layer(make_toy_env):
    env = make_toy_env()
    policy = FedPolicy(
        env.observation_space,
        env.action_space,
        constant_lr,
        net_arch=(8, 8),
        features_extractor_class=LinearExtractor,
    )
    groups = assert_partition(policy)
    assert groups[0] == [
        "features_extractor.linear.weight",
        "features_extractor.linear.bias",
        "policy_net.0.weight",
        "policy_net.0.bias",
    ]
    no_hidden = FedPolicy(env.observation_space, env.action_space, constant_lr, net_arch=())
    assert assert_partition(no_hidden) == [["action_net.weight", "action_net.bias"]]


def test_layer_groups_with_parametric_activation(make_toy_env):
    env = make_toy_env()
    policy = FedPolicy(
        env.observation_space, env.action_space, constant_lr, net_arch=(8, 4), activation_fn=nn.PReLU
    )
    groups = assert_partition(policy)
    assert groups[0] == ["policy_net.0.weight", "policy_net.0.bias", "policy_net.1.weight"]


# --- save / load and aliases ---------------------------------------------------------------


def test_save_load_roundtrip(tmp_path, hotspot_observation_space, hybrid_action_space):
    policy = HybridMlpPolicy(
        hotspot_observation_space,
        hybrid_action_space,
        constant_lr,
        net_arch=(64, 32),
        output_activation="sigmoid",
    )
    path = tmp_path / "policy.pt"
    policy.save(str(path))
    loaded = FedPolicy.load(str(path))
    assert loaded.net_arch == [64, 32] and loaded.output_activation == "sigmoid"

    obs = hotspot_obs(5)
    expected, _ = policy.predict(obs, deterministic=True)
    got, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(got["ris"], expected["ris"])
    np.testing.assert_array_equal(got["flight"], expected["flight"])
    obs_t = th.as_tensor(obs)
    with th.no_grad():
        actions, log_prob = policy(obs_t)
        assert th.allclose(loaded.log_prob(obs_t, actions), log_prob, atol=1e-5)
        assert th.allclose(loaded.entropy(obs_t), policy.entropy(obs_t))
    assert loaded.layer_groups() == policy.layer_groups()


def test_hybrid_policy_rejects_box_env():
    env = gym.make("Pendulum-v1")
    with pytest.raises(ValueError, match=r"HybridMlpPolicy.*Box\(-2\.0, 2\.0, \(1,\), float32\)"):
        HybridMlpPolicy(env.observation_space, env.action_space, constant_lr)


def test_output_activation_needs_hybrid_action():
    env = gym.make("CartPole-v1")
    with pytest.raises(ValueError, match=r"output_activation.*Discrete"):
        FedPolicy(env.observation_space, env.action_space, constant_lr, output_activation="sigmoid")


def test_policy_aliases():
    assert policy_aliases == {"MlpPolicy": FedPolicy, "HybridMlpPolicy": HybridMlpPolicy}
    assert MlpPolicy is FedPolicy and issubclass(HybridMlpPolicy, FedPolicy)


# --- the toy problem is learnable ----------------------------------------------------------


def test_policy_gradient_learns_toy_env():
    """A few hundred REINFORCE steps on the toy env's one-step reward raise it clearly."""
    th.manual_seed(0)
    env = ToyHybridEnv()
    policy = FedPolicy(env.observation_space, env.action_space, lambda _: 3e-3, net_arch=(64, 64))
    rng = np.random.default_rng(0)

    def mean_reward(obs: np.ndarray, action: dict[str, np.ndarray]) -> np.ndarray:
        target_flight = (obs[:, :2] + 1.0) / 2.0
        target_level = np.minimum(np.floor((obs[:, 3] + 1.0) / 2.0 * env.n_levels), env.n_levels - 1)
        flight_error = np.abs(action["flight"] - target_flight).mean(1)
        return 1.0 - flight_error + (action["ris"] == target_level[:, None]).mean(1)

    eval_obs = rng.uniform(-1, 1, (512, 4)).astype(np.float32)
    before = mean_reward(eval_obs, policy.predict(eval_obs, deterministic=True)[0]).mean()
    for _ in range(150):
        obs = rng.uniform(-1, 1, (256, 4)).astype(np.float32)
        obs_t = th.as_tensor(obs)
        with th.no_grad():
            actions, _ = policy(obs_t)
        env_actions = {"flight": actions[:, :2].numpy(), "ris": actions[:, 2:].long().numpy()}
        reward = th.as_tensor(mean_reward(obs, env_actions), dtype=th.float32)
        advantage = (reward - reward.mean()) / (reward.std() + 1e-8)
        loss = -(advantage * policy.log_prob(obs_t, actions)).mean()
        policy.optimizer.zero_grad()
        loss.backward()
        policy.optimizer.step()
    after = mean_reward(eval_obs, policy.predict(eval_obs, deterministic=True)[0]).mean()
    assert after > before + 0.4, (before, after)
