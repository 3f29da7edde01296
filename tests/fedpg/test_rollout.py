"""Batched trace sampling: shapes, masks for variable-length episodes, autoreset modes."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from toy_envs import ToyHybridEnv

from sb3_fed.fedpg.policies import FedPolicy
from sb3_fed.rollout import (
    FederatedVecEnv,
    TraceBatch,
    VectorEnvCache,
    make_vector_env,
    policy_log_probs,
    sample_traces,
    to_env_actions,
)


def _policy_for(env) -> FedPolicy:
    th.manual_seed(0)
    return FedPolicy(env.single_observation_space, env.single_action_space, lambda _: 1e-3, net_arch=[16])


def _sync_cartpole(n: int, mode: AutoresetMode = AutoresetMode.NEXT_STEP) -> SyncVectorEnv:
    return SyncVectorEnv([lambda: gym.make("CartPole-v1") for _ in range(n)], autoreset_mode=mode)


def test_cartpole_traces_end_at_first_termination():
    env = _sync_cartpole(6)
    policy = _policy_for(env)
    th.manual_seed(1)
    traces = sample_traces(env, policy, seed=10)
    batch, horizon = traces.mask.shape
    assert batch == 6 and traces.observations.shape == (6, horizon, 4)
    assert traces.actions.shape == (6, horizon) and traces.rewards.shape == (6, horizon)
    lengths = traces.lengths
    assert int(lengths.max()) == horizon and int(lengths.min()) < horizon  # variable lengths
    # masks are prefixes, padded rewards are zero, returns equal lengths for CartPole
    expected_mask = th.arange(horizon)[None, :] < lengths[:, None]
    assert th.equal(traces.mask, expected_mask)
    assert th.all(traces.rewards[~traces.mask] == 0.0)
    assert th.equal(traces.returns, lengths.float())
    assert traces.n_steps == int(lengths.sum()) and traces.n_traces == 6

    # replaying copy i's actions in a fresh single env (seed 10 + i, as SyncVectorEnv seeds) ends at the same step
    for i in range(6):
        single = gym.make("CartPole-v1")
        obs, _ = single.reset(seed=10 + i)
        for t in range(int(lengths[i])):
            np.testing.assert_allclose(traces.observations[i, t].numpy(), obs, rtol=1e-6)
            obs, _, terminated, truncated, _ = single.step(int(traces.actions[i, t]))
            assert (terminated or truncated) == (t == int(lengths[i]) - 1)


@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.DISABLED])
def test_autoreset_modes_give_the_same_traces(mode):
    reference_env, env = _sync_cartpole(5), _sync_cartpole(5, mode)
    policy = _policy_for(env)
    th.manual_seed(3)
    reference = sample_traces(reference_env, policy, seed=4)
    th.manual_seed(3)
    traces = sample_traces(env, policy, seed=4)
    assert th.equal(traces.mask, reference.mask)
    assert th.equal(traces.actions[traces.mask], reference.actions[reference.mask])
    assert th.equal(traces.valid_observations(), reference.valid_observations())


def test_native_vector_env_and_log_probs():
    env = make_vector_env("CartPole-v1", 7)
    assert type(env).__name__ == "CartPoleVectorEnv"
    policy = _policy_for(env)
    traces = sample_traces(env, policy, seed=0)
    assert traces.n_traces == 7
    recomputed = policy_log_probs(policy, traces)
    th.testing.assert_close(recomputed, traces.log_probs, rtol=1e-5, atol=1e-5)
    assert th.all(traces.log_probs[~traces.mask] == 0.0)


def test_hybrid_traces():
    env = make_vector_env(ToyHybridEnv, 4)
    policy = _policy_for(env)
    traces = sample_traces(env, policy, seed=0)
    assert traces.observations.shape == (4, 5, 4)
    assert traces.actions.shape == (4, 5, 2 + 3) and traces.actions.dtype == th.float32
    assert th.all(traces.mask) and traces.n_steps == 20
    env_actions = to_env_actions(traces.actions[:, 0].numpy(), env.single_action_space)
    assert set(env_actions) == {"flight", "ris"} and env_actions["ris"].dtype == np.int64


def test_same_seeds_same_traces_and_max_steps():
    env = make_vector_env("Pendulum-v1", 3)
    policy = _policy_for(env)
    th.manual_seed(5)
    a = sample_traces(env, policy, seed=1, max_steps=17)
    th.manual_seed(5)
    b = sample_traces(env, policy, seed=1, max_steps=17)
    assert a.mask.shape == (3, 17) and th.all(a.mask)  # cut at max_steps
    assert th.equal(a.actions, b.actions) and th.equal(a.rewards, b.rewards)
    clipped = to_env_actions(np.array([[5.0], [-5.0]]), env.single_action_space)
    np.testing.assert_array_equal(clipped, [[2.0], [-2.0]])


def test_pad_is_the_inverse_of_valid_selection():
    mask = th.tensor([[True, True, False], [True, False, False]])
    batch = TraceBatch(th.zeros(2, 3, 1), th.zeros(2, 3), th.zeros(2, 3), mask, th.zeros(2, 3))
    padded = batch.pad(th.tensor([1.0, 2.0, 3.0]))
    assert th.equal(padded, th.tensor([[1.0, 2.0, 0.0], [3.0, 0.0, 0.0]]))


def test_make_vector_env_kinds_and_cache():
    instance = gym.make("CartPole-v1")
    from_instance = make_vector_env(instance, 2)
    assert isinstance(from_instance, SyncVectorEnv) and from_instance.envs[0] is not instance
    assert isinstance(make_vector_env(lambda: gym.make("CartPole-v1"), 2), SyncVectorEnv)
    with pytest.raises(TypeError):
        make_vector_env(3, 2)
    built = []
    cache = VectorEnvCache(lambda n: built.append(n) or make_vector_env("CartPole-v1", n))
    assert cache.get(3) is cache.get(3) and built == [3]
    cache.get(4)
    assert built == [3, 4]
    cache.close()


def test_federated_vec_env_from_list_and_id():
    fed = FederatedVecEnv.from_spec("CartPole-v1", n_nodes=3)
    assert fed.n_nodes == 3 and fed.num_envs == 1 and not fed.has_virtual_env
    assert fed.node_vec_env(1, 4).num_envs == 4
    # without a virtual env the master's batches come from the nodes in turn
    assert fed.master_vec_env(0, 2) is fed.node_vec_env(0, 2)
    assert fed.master_vec_env(4, 2) is fed.node_vec_env(1, 2)
    listed = FederatedVecEnv.from_spec([ToyHybridEnv, ToyHybridEnv])
    assert listed.n_nodes == 2
    with pytest.raises(ValueError, match="n_nodes"):
        FederatedVecEnv.from_spec("CartPole-v1")
