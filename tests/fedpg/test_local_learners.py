"""FedPG with stock SB3 algorithms as local learners (sb3_fed.local_learners): API, layer map,
pseudo-gradients, save/load, callbacks, logging, bad input, TRPO, SAGIN end to end."""

from __future__ import annotations

import copy
import warnings

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import A2C, PPO, SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.utils import obs_as_tensor
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor
from toy_envs import ToyHybridEnv

from sb3_fed import FedCallback, FedPG
from sb3_fed.common.hybrid_policy import HybridActorCriticPolicy
from sb3_fed.common.vec_env import BatchedVecEnv
from sb3_fed.fedpg.policies import FedPolicy
from sb3_fed.local_learners import flatten_hybrid_federation, make_layer_map

TINY = dict(net_arch=[16, 16])
PPO_FAST = dict(n_steps=32, batch_size=32, n_epochs=2)


def _ppo_fedpg(n_nodes: int = 3, **kwargs) -> FedPG:
    defaults = dict(
        n_nodes=n_nodes,
        local_learner=PPO,
        local_learner_kwargs=PPO_FAST,
        master=None,
        policy_kwargs=TINY,
        seed=0,
        device="cpu",
    )
    defaults.update(kwargs)
    return FedPG("MlpPolicy", "CartPole-v1", **defaults)


def _flat(policy: th.nn.Module, names: list[str]) -> th.Tensor:
    params = dict(policy.named_parameters())
    return th.cat([params[name].detach().flatten() for name in names])


class Record(FedCallback):
    def __init__(self):
        super().__init__()
        self.calls: dict[str, int] = {}
        self.gradients: list[th.Tensor] = []
        self.metrics: list[dict] = []

    def _count(self, hook):
        self.calls[hook] = self.calls.get(hook, 0) + 1

    def _on_local_gradients(self, data):
        self._count("local_gradients")
        self.gradients.append(data.gradients.clone())

    def _on_personalization(self, data):
        self._count("personalization")

    def _on_aggregation(self, data):
        self._count("aggregation")

    def _on_master_step(self, data):
        self._count("master_step")

    def _on_epoch_end(self, data):
        self._count("epoch_end")
        self.metrics.append(dict(data.metrics))

    def _on_rollout_start(self):
        self._count("rollout_start")

    def _on_step(self):
        self._count("step")
        return True


# --- API --------------------------------------------------------------------------------------


def test_ppo_local_learners_api():
    with pytest.warns(UserWarning, match="falling back to master=None"):
        model = _ppo_fedpg(master="svrpg")
    assert model.master is None
    assert isinstance(model.policy, ActorCriticPolicy) and type(model.policy) is ActorCriticPolicy
    learners = model._local_learners.learners
    assert len(learners) == 3 and all(isinstance(learner, PPO) for learner in learners)
    # the nodes' policies are the learners' policies, and start as copies of the global one
    for node, learner in enumerate(learners):
        assert model.node_policies[node] is learner.policy
        assert learner.policy is not model.policy
        for a, b in zip(learner.policy.parameters(), model.policy.parameters()):
            assert th.equal(a, b)
    assert isinstance(model.policy.optimizer, th.optim.SGD)  # the server's step, lr 1 by default
    assert model.policy.optimizer.param_groups[0]["lr"] == 1.0

    model.learn(total_timesteps=3 * 32 * 2)
    assert model.num_timesteps == 192 and model._n_epochs == 2
    assert all(learner.num_timesteps == 64 for learner in learners)
    # traces: the episodes the learners completed (Monitor's), all in the episode buffer here
    assert 0 < model.num_traces == len(model.ep_info_buffer) < 100
    obs = model.env.reset()
    action, _ = model.predict(obs, deterministic=True)
    node_action, _ = model.predict(obs, node=2, deterministic=True)
    assert action.shape == node_action.shape == (1,)
    assert model.env.action_space.contains(int(action[0]))


def test_no_warning_with_master_none_and_learner_kwargs_are_used():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = _ppo_fedpg(local_learner_kwargs=dict(n_steps=16, batch_size=8, n_epochs=3, gamma=0.9))
    learner = model._local_learners.learners[0]
    assert (learner.n_steps, learner.batch_size, learner.n_epochs, learner.gamma) == (16, 8, 3, 0.9)
    assert learner.seed != model._local_learners.learners[1].seed  # derived per node from the model seed


def test_a2c_keeps_its_own_optimizer():
    model = FedPG(
        "MlpPolicy",
        "CartPole-v1",
        n_nodes=2,
        local_learner=A2C,
        local_learner_kwargs=dict(n_steps=8),
        master=None,
        policy_kwargs=TINY,
        seed=0,
        device="cpu",
    )
    assert all(isinstance(p.optimizer, th.optim.RMSprop) for p in model.node_policies)
    model.learn(total_timesteps=2 * 8 * 3)
    assert model.num_timesteps == 48


# --- layer map ---------------------------------------------------------------------------------


def test_default_layer_map_of_actor_critic_policy():
    model = FedPG(
        "MlpPolicy",
        "Pendulum-v1",  # Box action: log_std joins the head
        n_nodes=2,
        local_learner=PPO,
        local_learner_kwargs=PPO_FAST,
        master=None,
        policy_kwargs=dict(net_arch=dict(pi=[16, 16], vf=[8])),
        seed=0,
        device="cpu",
    )
    lmap = model._local_learners.layer_map
    assert lmap.groups == [
        ["mlp_extractor.policy_net.0.weight", "mlp_extractor.policy_net.0.bias"],
        ["mlp_extractor.policy_net.2.weight", "mlp_extractor.policy_net.2.bias"],
        ["log_std", "action_net.weight", "action_net.bias"],
    ]
    assert lmap.local == [
        "mlp_extractor.value_net.0.weight",
        "mlp_extractor.value_net.0.bias",
        "value_net.weight",
        "value_net.bias",
    ]
    assert model._n_layers == 3 and model._param_names == lmap.federated
    assert model.personalization_strategy.n_layers == 3


def test_value_net_is_local_and_layers_compose():
    model = _ppo_fedpg(personalization="fixed", e0=1)
    lmap = model._local_learners.layer_map
    global_value_before = _flat(model.policy, lmap.local).clone()
    model.learn(total_timesteps=3 * 32 * 3)
    # the global model's critic is never touched; every node trained its own
    assert th.equal(_flat(model.policy, lmap.local), global_value_before)
    values = [_flat(policy, lmap.local) for policy in model.node_policies]
    assert not th.equal(values[0], values[1]) and not th.equal(values[0], global_value_before)
    # composition: layers z >= e_n = 1 are the global ones, layer 0 the node's own
    policy = model.get_node_policy(1)
    assert th.equal(
        _flat(policy, lmap.groups[1] + lmap.groups[2]), _flat(model.policy, lmap.groups[1] + lmap.groups[2])
    )
    assert not th.equal(_flat(policy, lmap.groups[0]), _flat(model.policy, lmap.groups[0]))
    # and the node's critic survives the composition
    assert th.equal(_flat(policy, lmap.local), values[1])


def test_layer_map_override_and_its_errors():
    custom = [["mlp_extractor.policy_net.0", "mlp_extractor.policy_net.2"], ["action_net", "value_net"]]
    model = _ppo_fedpg(layer_map=custom, e0=0)
    lmap = model._local_learners.layer_map
    assert lmap.n_layers == 2 and model._n_layers == 2
    assert lmap.groups[1] == ["action_net.weight", "action_net.bias", "value_net.weight", "value_net.bias"]
    assert lmap.local == [name for name in lmap.names if name.startswith("mlp_extractor.value_net")]
    # a callable gets the policy
    model = _ppo_fedpg(layer_map=lambda policy: [["mlp_extractor.policy_net"], ["action_net"]], e0=0)
    assert len(model._local_learners.layer_map.groups[0]) == 4

    policy = model.node_policies[0]
    with pytest.raises(ValueError, match="names no parameter"):
        make_layer_map(policy, [["mlp_extractor.policy_net.9"], ["action_net"]])
    with pytest.raises(ValueError, match="is in layers 0 and 1"):
        make_layer_map(policy, [["mlp_extractor.policy_net"], ["mlp_extractor.policy_net.0"]])
    with pytest.raises(ValueError, match="non-empty list"):
        make_layer_map(policy, [["action_net"], []])
    with pytest.raises(ValueError, match="non-empty list of layers"):
        make_layer_map(policy, "action_net")
    with pytest.raises(ValueError, match="e0 must be"):
        _ppo_fedpg(layer_map=custom, e0=2)  # Z = 2


# --- pseudo-gradients ------------------------------------------------------------------------


def test_pseudo_gradient_has_the_loss_gradient_sign():
    """With plain SGD inside A2C (one step on the whole rollout), mu_n = lr * grad L_A2C(theta_before)."""
    lr = 0.05
    model = FedPG(
        "MlpPolicy",
        "CartPole-v1",
        n_nodes=2,
        personalization="none",
        local_learner=A2C,
        local_learner_kwargs=dict(
            n_steps=20, learning_rate=lr, max_grad_norm=1e9, normalize_advantage=False, use_rms_prop=False
        ),
        master=None,
        policy_kwargs=dict(net_arch=[8], optimizer_class=th.optim.SGD, optimizer_kwargs={}),
        seed=0,
        device="cpu",
    )
    names = model._param_names
    before = copy.deepcopy(model.policy)
    record = Record()
    model.learn(total_timesteps=2 * 20, callback=record)
    assert len(record.gradients) == 1
    learner = model._local_learners.learners[0]
    data = next(learner.rollout_buffer.get(batch_size=None))
    values, log_prob, entropy = before.evaluate_actions(data.observations, data.actions.long().flatten())
    policy_loss = -(data.advantages * log_prob).mean()
    value_loss = th.nn.functional.mse_loss(data.returns, values.flatten())
    loss = policy_loss + learner.ent_coef * -entropy.mean() + learner.vf_coef * value_loss
    params = dict(before.named_parameters())
    grads = th.autograd.grad(loss, [params[name] for name in names])
    expected = lr * th.cat([g.flatten() for g in grads])
    mu_0 = record.gradients[0][0]
    assert th.allclose(mu_0, expected, rtol=1e-4, atol=1e-7)
    assert float(mu_0 @ expected) > 0


def test_server_step_is_fedavg_with_unit_rate():
    """personalization="none", server_learning_rate=1: the new global layers are the nodes' mean."""
    model = _ppo_fedpg(personalization="none")
    names = model._param_names
    theta_0 = _flat(model.policy, names).clone()
    record = Record()
    model.learn(total_timesteps=3 * 32, callback=record)
    after = th.stack([_flat(policy, names) for policy in model.node_policies])  # not composed yet
    assert th.allclose(record.gradients[0], theta_0 - after, atol=1e-7)
    assert th.allclose(_flat(model.policy, names), after.mean(dim=0), atol=1e-6)
    # half the server rate: half way
    model = _ppo_fedpg(personalization="none", server_learning_rate=0.5)
    model.learn(total_timesteps=3 * 32)
    after = th.stack([_flat(policy, names) for policy in model.node_policies])
    assert th.allclose(_flat(model.policy, names), 0.5 * (theta_0 + after.mean(dim=0)), atol=1e-6)


def test_local_update_false_restores_the_own_layers():
    model = _ppo_fedpg(personalization="fixed", e0=1, local_update=False)
    names0 = model._local_learners.layer_map.groups[0]
    start = _flat(model.node_policies[0], names0).clone()
    model.learn(total_timesteps=3 * 32 * 2)
    assert th.equal(_flat(model.node_policies[0], names0), start)


def test_runs_are_repeatable_and_seeded_per_node():
    a, b = _ppo_fedpg(personalization="adaptive"), _ppo_fedpg(personalization="adaptive")
    th.manual_seed(123)  # the global generators do not matter
    a.learn(total_timesteps=3 * 32 * 2)
    b.learn(total_timesteps=3 * 32 * 2)
    for p, q in zip(a.policy.parameters(), b.policy.parameters()):
        assert th.equal(p, q)
    for p, q in zip(a.node_policies.parameters(), b.node_policies.parameters()):
        assert th.equal(p, q)
    # another seed, another run; set_random_seed restarts the nodes' generators too
    c = _ppo_fedpg(personalization="adaptive", seed=1)
    c.learn(total_timesteps=3 * 32 * 2)
    assert not th.equal(_flat(c.policy, c._param_names), _flat(a.policy, a._param_names))
    d, e = _ppo_fedpg(), _ppo_fedpg()
    d.set_random_seed(7)
    e.set_random_seed(7)
    d.learn(total_timesteps=3 * 32)
    e.learn(total_timesteps=3 * 32)
    assert th.equal(_flat(d.policy, d._param_names), _flat(e.policy, e._param_names))


# --- save / load ------------------------------------------------------------------------------


def test_save_load_continues_exactly(tmp_path):
    kwargs = dict(personalization="adaptive", threshold_mode="relative", thresholds=(0.9, 1.0))
    steps = 3 * 32 * 2
    reference = _ppo_fedpg(**kwargs)
    reference.learn(total_timesteps=steps)
    reference.learn(total_timesteps=steps, reset_num_timesteps=False)

    model = _ppo_fedpg(**kwargs)
    model.learn(total_timesteps=steps)
    model.save(tmp_path / "fed_ppo")
    loaded = FedPG.load(tmp_path / "fed_ppo", env="CartPole-v1")
    assert loaded.local_learner is PPO and loaded.master is None and loaded.n_nodes == 3
    assert loaded.num_timesteps == steps
    np.testing.assert_array_equal(loaded._partition, model._partition)
    loaded.learn(total_timesteps=steps, reset_num_timesteps=False)

    assert loaded.num_timesteps == reference.num_timesteps == 2 * steps
    np.testing.assert_array_equal(loaded._partition, reference._partition)
    for p, q in zip(loaded.policy.parameters(), reference.policy.parameters()):
        assert th.equal(p, q)
    for p, q in zip(loaded.node_policies.parameters(), reference.node_policies.parameters()):
        assert th.equal(p, q)
    opt_a = loaded.node_policies[1].optimizer.state_dict()["state"]
    opt_b = reference.node_policies[1].optimizer.state_dict()["state"]
    assert all(th.equal(opt_a[k]["exp_avg"], opt_b[k]["exp_avg"]) for k in opt_b)


def test_load_without_env_predicts_then_set_env_trains(tmp_path):
    model = _ppo_fedpg()
    model.learn(total_timesteps=3 * 32)
    model.save(tmp_path / "fed_ppo")
    loaded = FedPG.load(tmp_path / "fed_ppo")
    obs = np.zeros(4, dtype=np.float32)
    for node in range(3):
        assert (
            loaded.predict(obs, node=node, deterministic=True)[0]
            == model.predict(obs, node=node, deterministic=True)[0]
        )
    with pytest.raises(RuntimeError, match="loaded without an env"):
        loaded._local_learners.learners[0].env.reset()
    loaded.set_env("CartPole-v1")
    loaded.learn(total_timesteps=3 * 32, reset_num_timesteps=False)
    assert loaded.num_timesteps == 2 * 3 * 32


# --- callbacks and logging ---------------------------------------------------------------------


def test_callbacks_fire_and_hooks_take_effect():
    model = _ppo_fedpg(personalization="adaptive", threshold_mode="relative", thresholds=(0.9, 1.0))
    record = Record()
    model.learn(total_timesteps=3 * 32 * 3, callback=record)
    for hook in ("local_gradients", "personalization", "aggregation", "master_step", "epoch_end", "step"):
        assert record.calls[hook] == 3, hook
    assert record.calls["rollout_start"] == 3  # SB3's hooks bracket each epoch's local rollouts
    assert record.gradients[0].shape == (3, _flat(model.policy, model._param_names).numel())
    metrics = record.metrics[-1]
    assert {f"fed/partition_node_{n}" for n in range(3)} <= set(metrics)
    assert np.isfinite(metrics["train/local_loss"]) and np.isfinite(metrics["rollout/total_reward"])

    class ZeroMu(FedCallback):
        def _on_aggregation(self, data):
            data.mu = th.zeros_like(data.mu)

    model = _ppo_fedpg()
    start = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=3 * 32 * 2, callback=ZeroMu())
    assert all(th.equal(p, q) for p, q in zip(model.policy.parameters(), start))

    class StopAfterOne(FedCallback):
        def _on_epoch_end(self, data):
            return False

    model = _ppo_fedpg()
    model.learn(total_timesteps=10_000, callback=StopAfterOne())
    assert model._n_epochs == 1

    class SB3Counter(BaseCallback):
        calls = 0

        def _on_step(self):
            SB3Counter.calls += 1
            return True

    _ppo_fedpg().learn(total_timesteps=3 * 32 * 2, callback=SB3Counter())
    assert SB3Counter.calls == 2  # once per epoch, not per learner step


def test_node_logs_are_nested_under_the_node_prefix(tmp_path):
    model = _ppo_fedpg()
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(total_timesteps=3 * 32 * 2)
    header = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    for node in range(3):
        assert f"node_{node}/train/approx_kl" in header
        assert f"node_{node}/train/loss" in header
        assert f"rollout/total_reward_node_{node}" in header
    assert "train/approx_kl" not in header  # nothing of a learner leaks outside its prefix
    assert {"fed/grad_distance_mean", "time/traces", "train/local_loss"} <= set(header)
    assert len((tmp_path / "progress.csv").read_text().splitlines()) == 3  # one row per epoch


# --- bad input -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "learner, match",
    [
        (SAC, "SAC, an off-policy algorithm"),
        ("PPO", "OnPolicyAlgorithm subclass"),
        (FedPolicy, "OnPolicyAlgorithm subclass"),
    ],
)
def test_local_learner_must_be_an_on_policy_algorithm_class(learner, match):
    with pytest.raises(TypeError, match=match):
        _ppo_fedpg(local_learner=learner)


def test_bad_local_learner_input():
    instance = PPO("MlpPolicy", "CartPole-v1", n_steps=32, batch_size=32, device="cpu")
    with pytest.raises(TypeError, match="got an instance"):
        _ppo_fedpg(local_learner=instance)
    with pytest.raises(ValueError, match=r"PPO does not take \['n_step'\]"):
        _ppo_fedpg(local_learner_kwargs=dict(n_step=32))
    with pytest.raises(ValueError, match=r"\['seed'\] are set by FedPG"):
        _ppo_fedpg(local_learner_kwargs=dict(seed=3))
    with pytest.raises(ValueError, match=r"\['policy_kwargs'\] are set by FedPG"):
        _ppo_fedpg(local_learner_kwargs=dict(policy_kwargs=TINY))
    with pytest.raises(TypeError, match="must be a dict"):
        _ppo_fedpg(local_learner_kwargs=[("n_steps", 32)])
    with pytest.raises(ValueError, match="could not build PPO"):
        _ppo_fedpg(local_learner_kwargs=dict(n_steps=32, batch_size=1))  # PPO's own check
    with pytest.raises(ValueError, match="server_learning_rate must be"):
        _ppo_fedpg(server_learning_rate=-1.0)
    with pytest.raises(ValueError, match="has no policy 'CnnPolicyX'"):
        FedPG("CnnPolicyX", "CartPole-v1", n_nodes=2, local_learner=PPO, local_learner_kwargs=PPO_FAST)
    for name, value in [("local_learner_kwargs", dict(n_steps=5)), ("layer_map", [["a"]])]:
        with pytest.raises(ValueError, match=f"{name} applies to local learners only"):
            FedPG("MlpPolicy", "CartPole-v1", n_nodes=2, **{name: value})
    with pytest.raises(ValueError, match="server_learning_rate applies to local learners only"):
        FedPG("MlpPolicy", "CartPole-v1", n_nodes=2, server_learning_rate=1.0)
    with pytest.raises(ValueError, match="local_learner_n_envs applies to local learners only"):
        FedPG("MlpPolicy", "CartPole-v1", n_nodes=2, local_learner_n_envs=4)
    for bad in (0, 2.0, True):
        with pytest.raises(ValueError, match="local_learner_n_envs must be an integer >= 1"):
            _ppo_fedpg(local_learner_n_envs=bad)


def test_hybrid_dict_action_needs_the_flatten_wrapper():
    with pytest.raises(ValueError, match="flatten_hybrid_federation"):
        FedPG("MlpPolicy", [ToyHybridEnv] * 2, local_learner=PPO, local_learner_kwargs=PPO_FAST, master=None)


# --- other learners ---------------------------------------------------------------------------------


def test_trpo_runs_one_round():
    trpo = pytest.importorskip("sb3_contrib").TRPO
    model = FedPG(
        "MlpPolicy",
        "CartPole-v1",
        n_nodes=2,
        local_learner=trpo,
        local_learner_kwargs=dict(n_steps=64, batch_size=64, n_critic_updates=2),
        master=None,
        policy_kwargs=TINY,
        seed=0,
        device="cpu",
    )
    start = _flat(model.policy, model._param_names).clone()
    record = Record()
    model.learn(total_timesteps=2 * 64, callback=record)
    assert model._n_epochs == 1 and model.num_timesteps == 128
    assert th.isfinite(record.gradients[0]).all() and record.gradients[0].abs().sum() > 0
    assert not th.equal(_flat(model.policy, model._param_names), start)
    assert np.isfinite(record.metrics[0]["train/local_loss"])  # -policy_objective


class FedPolicyReinforce(OnPolicyAlgorithm):
    """A minimal custom on-policy learner whose policy is a FedPolicy: REINFORCE on reward-to-go."""

    policy_aliases = {"MlpPolicy": FedPolicy}

    def __init__(
        self,
        policy,
        env,
        learning_rate=1e-2,
        n_steps=32,
        policy_kwargs=None,
        seed=None,
        device="cpu",
        verbose=0,
    ):
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            n_steps=n_steps,
            gamma=0.99,
            gae_lambda=1.0,
            ent_coef=0.0,
            vf_coef=0.0,
            max_grad_norm=10.0,
            use_sde=False,
            sde_sample_freq=-1,
            policy_kwargs=policy_kwargs,
            seed=seed,
            device=device,
            verbose=verbose,
            _init_setup_model=False,
        )
        self._setup_model()

    def _setup_model(self):
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        self.policy = self.policy_class(
            self.observation_space, self.action_space, self.lr_schedule, **self.policy_kwargs
        )
        self.rollout_buffer = None

    def collect_rollouts(self, env, callback, rollout_buffer, n_rollout_steps):
        self._batch = []
        callback.on_rollout_start()
        for _ in range(n_rollout_steps):
            with th.no_grad():
                actions, _ = self.policy(obs_as_tensor(self._last_obs, self.device))
            new_obs, rewards, dones, infos = env.step(actions.numpy())
            self.num_timesteps += env.num_envs
            callback.update_locals(locals())
            callback.on_step()
            self._update_info_buffer(infos, dones)
            self._batch.append((self._last_obs, actions, rewards, dones))
            self._last_obs = new_obs
        callback.on_rollout_end()
        return True

    def train(self):
        returns, running = [], 0.0
        for _, _, reward, done in reversed(self._batch):
            running = float(reward[0]) + self.gamma * running * (1.0 - float(done[0]))
            returns.append(running)
        returns = th.tensor(returns[::-1])
        obs = th.as_tensor(np.concatenate([o for o, *_ in self._batch]))
        actions = th.cat([a for _, a, *_ in self._batch])
        loss = -(self.policy.log_prob(obs, actions) * (returns - returns.mean())).mean()
        self.policy.optimizer.zero_grad()
        loss.backward()
        self.policy.optimizer.step()
        self._n_updates += 1
        self.logger.record("train/loss", float(loss.detach()))


def test_fedpolicy_learner_keeps_the_svrpg_master():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = FedPG(
            "MlpPolicy",
            "CartPole-v1",
            n_nodes=2,
            local_learner=FedPolicyReinforce,
            local_learner_kwargs=dict(n_steps=20),
            local_batch=8,
            master_batch=2,  # E[M] = 4
            server_learning_rate=1e-3,
            policy_kwargs=TINY,
            seed=0,
            device="cpu",
        )
    assert model.master == "svrpg" and type(model.policy) is FedPolicy
    assert model._local_learners.layer_map.local == []  # FedPolicy's own layer_groups
    record = Record()
    model.learn(total_timesteps=400, callback=record)
    assert record.calls["master_step"] > record.calls["epoch_end"]  # inner loops longer than m = 0
    assert any("train/master_loss" in m and np.isfinite(m["fed/iw_ess"]) for m in record.metrics)


# --- SAGIN ---------------------------------------------------------------------------------------

# 5 hotspots as in the paper, shrunk: K = 4 users, M = 8 elements, C = 4 levels, T = 10 slots.
SMALL = dict(n_users=4, n_elements=8, phase_levels=4, horizon=10)


def _node_rate(model, fed, node: int, episodes: int = 20) -> float:
    """Mean downlink rate (kbps per slot) of node n's personalised deterministic policy on its hotspot."""
    env = fed.make_env(node)
    rates = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=10_000 + episode)
        for _ in range(SMALL["horizon"]):
            action, _ = model.predict(obs, node=node, deterministic=True)
            obs, _, _, _, info = env.step(action)
            rates.append(info["mean_rate_bps"] / 1e3)
    return float(np.mean(rates))


@pytest.fixture(scope="module")
def sagin_federation():
    sagin_envs = pytest.importorskip("sagin_envs")
    return sagin_envs.make_federation(n_hotspots=5, seed=0, **SMALL)


def _sagin_fedpg(fed, **kwargs) -> FedPG:
    defaults = dict(
        personalization="adaptive",
        threshold_mode="relative",
        thresholds=(0.9, 1.0),
        local_learner=PPO,
        local_learner_kwargs=dict(n_steps=100, batch_size=50, n_epochs=10, learning_rate=1e-3, gamma=0.5),
        master=None,
        policy_kwargs=dict(net_arch=[32, 32]),
        seed=0,
        device="cpu",
    )
    defaults.update(kwargs)
    return FedPG("HybridMlpPolicy", flatten_hybrid_federation(fed), **defaults)


def test_sagin_ppo_local_end_to_end(sagin_federation, tmp_path):
    """FedPG-AP with PPO nodes on the 5-hotspot federation: build, two epochs, predict, save/load."""
    model = _sagin_fedpg(sagin_federation, local_learner_kwargs=dict(n_steps=20, batch_size=20, n_epochs=1))
    assert isinstance(model.policy, HybridActorCriticPolicy) and model.policy.phase_levels == 4
    assert model.action_space == spaces.Box(0.0, 1.0, (10,), np.float32)  # 2 flight + M = 8 phases
    assert model.env.has_virtual_env  # model.env is the (flattened) virtual env
    record = Record()
    model.learn(total_timesteps=2 * 5 * 20, callback=record)
    assert model.num_timesteps == 200 and model.num_traces == 20  # 10-slot episodes, 2 per node and round
    assert all(f"rollout/total_reward_node_{n}" in record.metrics[-1] for n in range(5))
    env = flatten_hybrid_federation(sagin_federation).make_env(3)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, node=3, deterministic=True)
    np.testing.assert_array_equal(action[2:] * 3, np.round(action[2:] * 3))  # phases on the level grid
    env.step(action)
    model.save(tmp_path / "sagin_ppo")
    loaded = FedPG.load(tmp_path / "sagin_ppo", env=flatten_hybrid_federation(sagin_federation))
    np.testing.assert_array_equal(loaded.predict(obs, node=3, deterministic=True)[0], action)
    loaded.learn(total_timesteps=100, reset_num_timesteps=False)
    assert loaded.num_timesteps == 300


def test_sagin_learners_with_a_tied_phase_vector_federate_it_in_the_head(sagin_federation):
    """policy_kwargs phase_logits='tied' reaches every PPO learner; the vector is part of the head, so
    after a round every node's vector is the global one, moved by the aggregated pseudo-gradients."""
    kwargs = dict(policy_kwargs=dict(net_arch=[32, 32], phase_logits="tied", phase_lr_scale=20.0))
    model = _sagin_fedpg(
        sagin_federation, local_learner_kwargs=dict(n_steps=20, batch_size=20, n_epochs=1), **kwargs
    )
    lmap = model._local_learners.layer_map
    assert lmap.groups[-1] == ["phase_logits", "phase_shared_logits", "action_net.weight", "action_net.bias"]
    learners = model._local_learners.learners
    assert all(learner.policy.phase_lr_scale == 20.0 for learner in learners)
    assert model.policy.action_net.out_features == 4  # the Betas only
    model.learn(total_timesteps=2 * 5 * 20)
    shared = model.policy.phase_shared_logits.detach()
    assert shared.abs().max() > 0
    for n in range(5):
        assert th.equal(model.get_node_policy(n).phase_shared_logits.detach(), shared)


def test_sagin_learners_step_batched_copies_of_their_node(sagin_federation, tmp_path):
    """local_learner_n_envs=4 on a federation: each learner steps VecMonitor(BatchedVecEnv) of 4
    natively batched copies of its own hotspot; n_steps = T makes a rollout one episode per copy;
    save/load continues exactly."""
    kwargs = dict(local_learner_kwargs=dict(n_steps=10, batch_size=20, n_epochs=1), local_learner_n_envs=4)
    model = _sagin_fedpg(sagin_federation, **kwargs)
    for node, learner in enumerate(model._local_learners.learners):
        assert isinstance(learner.env, VecMonitor) and isinstance(learner.env.venv, BatchedVecEnv)
        assert learner.env.num_envs == learner.n_envs == 4
        assert learner.env.venv.env.env.profiles[0] == sagin_federation.profiles[node]
    model.learn(total_timesteps=2 * 5 * 40)
    assert model.num_timesteps == 400 and model.num_traces == 2 * 5 * 4  # one trace per copy and round
    assert model._local_learners.learners[0].rollout_buffer.rewards.shape == (10, 4)

    reference = _sagin_fedpg(sagin_federation, **kwargs)
    reference.learn(total_timesteps=2 * 5 * 40)
    reference.learn(total_timesteps=5 * 40, reset_num_timesteps=False)
    model.save(tmp_path / "batched")
    loaded = FedPG.load(tmp_path / "batched", env=flatten_hybrid_federation(sagin_federation))
    assert loaded.local_learner_n_envs == 4
    loaded.learn(total_timesteps=5 * 40, reset_num_timesteps=False)
    for p, q in zip(loaded.node_policies.parameters(), reference.node_policies.parameters()):
        assert th.equal(p, q)


def test_node_envs_without_a_batched_factory_go_in_a_dummy_vec_env():
    model = _ppo_fedpg(
        local_learner_n_envs=2, local_learner_kwargs=dict(n_steps=16, batch_size=32, n_epochs=1)
    )
    learner = model._local_learners.learners[0]
    assert isinstance(learner.env, DummyVecEnv) and learner.env.num_envs == 2
    model.learn(total_timesteps=3 * 32)
    assert model.num_timesteps == 96
    twin = _ppo_fedpg(
        local_learner_n_envs=2, local_learner_kwargs=dict(n_steps=16, batch_size=32, n_epochs=1)
    )
    twin.learn(total_timesteps=3 * 32)
    for p, q in zip(model.node_policies.parameters(), twin.node_policies.parameters()):
        assert th.equal(p, q)


@pytest.mark.slow
def test_sagin_ppo_local_fedpg_ap_beats_random(sagin_federation):
    """
    PPO local learners with FedPG-AP (relative thresholds (0.9, 1.0), master=None) on the 5-hotspot
    SAGIN federation (K = 4, M = 8, C = 4, T = 10), HybridActorCriticPolicy [32, 32] on
    FlattenHybridAction nodes; budget 20,000 env steps in all (40 rounds of 100 steps per node,
    2,000 episodes). Metric: mean downlink rate per slot (kbps) of the nodes' personalised
    deterministic policies on their own hotspots, 20 evaluation episodes each.

    Measured (one torch thread), seeds 0 / 1 / 2: trained 2.92 / 2.87 / 2.84, untrained
    0.67 / 0.34 / 0.50; random reference 0.48, aligned-hover reference 3.81. About 45 s on an
    idle 2-core machine. The test asks for 4 x random (measured 4.9 x or more) and 3 x untrained.
    Since relative thresholds scale with the median of the nodes' median distances (robust to
    faulty nodes) instead of the median over all pairs, seed 0 trains to 2.36 (measured once).
    """
    sagin_envs = pytest.importorskip("sagin_envs")
    flat = flatten_hybrid_federation(sagin_federation)
    model = _sagin_fedpg(sagin_federation)
    reference = sagin_envs.evaluate_reference_policies(
        sagin_federation, episodes=20, seed=123, policies=["random"]
    )
    random_rate = float(np.mean(reference["random"]))
    untrained = np.mean([_node_rate(model, flat, node) for node in range(5)])
    record = Record()
    model.learn(total_timesteps=20_000, callback=record)
    trained = np.mean([_node_rate(model, flat, node) for node in range(5)])
    assert len(record.metrics) == 40
    assert random_rate == pytest.approx(0.481, abs=0.01)
    assert trained > 4.0 * random_rate, (trained, untrained, random_rate)
    assert trained > 3.0 * untrained, (trained, untrained, random_rate)
    assert trained == pytest.approx(2.36, abs=0.25)  # seed 0; the tolerance covers other torch builds
