"""IndependentSVRPG: the paper's non-federated baseline, every node learning alone with SVRPG (Sec. V.A).

A sibling of :class:`~sb3_fed.fedpg.FedPG` on :class:`~sb3_fed.fedpg.base.FederatedAlgorithm`,
as SB3's A2C is of PPO: it shares the loop, the GPOMDP local round and the SVRPG inner loop, and
its :meth:`IndependentSVRPG.server_update` runs every node's own inner loop instead of a master.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.type_aliases import Schedule

from sb3_fed.common.step_sizes import update_learning_rate
from sb3_fed.fedpg.base import FederatedAlgorithm
from sb3_fed.fedpg.policies import FedPolicy
from sb3_fed.local_round import LocalRound
from sb3_fed.master import MasterStep
from sb3_fed.personalization import NoPersonalization
from sb3_fed.rollout import TraceBatch

__all__ = ["IndependentSVRPG"]


class IndependentSVRPG(FederatedAlgorithm):
    """
    The paper's non-federated baseline "SVRPG" (Sec. V.A): every node learns alone with SVRPG.

    Each epoch, node n takes the snapshot theta_tilde_n = theta_n, estimates mu_n from B traces
    of its own env (GPOMDP), draws M_n ~ Geom(B / (B + b)) and runs the SVRPG inner loop with b
    traces of its own env per step, with its own optimizer. No information is shared: there is
    no global policy. ``model.policy`` *is* node 0's policy (so SB3 tools and ``predict(obs)``
    work); ``predict(obs, node=n)`` uses node n's. Logged keys are FedPG's, with
    ``fed/inner_loop_length`` the mean M_n and the gradient distances logged for comparison
    (``fed/partition_node_{n}`` is 0: nothing is shared). FedCallback hooks: ``on_local_gradients``,
    ``on_master_step`` (for each node's inner steps, ``data.node`` set) and ``on_epoch_end``.

    :param policy: The policy model to use (``"HybridMlpPolicy"``, ``"MlpPolicy"`` or a class).
    :param env: The nodes, as for :class:`~sb3_fed.fedpg.FedPG` (a virtual env is not used).
    :param local_batch: B: snapshot traces per node per epoch, uniform on [low, high].
    :param master_batch: b: traces per inner step of each node.
    :param learning_rate: Step size of every node (Adam by default), float or schedule.
    :param gamma: Discount factor of the reward-to-go.
    :param normalize_advantage: Per-trajectory normalisation of the reward-to-go.
    :param advantage_eps: Added to the std in that normalisation.
    :param iw: ``"trajectory"`` or ``"per_step"`` importance weights.
    :param iw_clip: Truncation of the importance weights, or None.
    :param inner_loop: ``"scsg"`` or ``"fedpg_br"`` inner-loop length convention.
    :param credit: ``"joint"`` (the paper), ``"factored"`` or ``"factored-slot"`` (beyond the paper), see
        :class:`~sb3_fed.fedpg.FedPG`.
    :param n_nodes: Number of nodes when ``env`` is a single env id / env / factory.
    :param env_kwargs: Keyword arguments of ``gym.make`` / ``gym.make_vec`` for env ids.
    :param max_episode_steps: Cap on a trace's length.
    :param stats_window_size: Window size for the rollout logging.
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param monitor_wrapper: Wrap ``model.env`` in a ``Monitor``.
    :param policy_kwargs: additional arguments to be passed to the policy on creation
    :param verbose: Verbosity level.
    :param seed: Seed for the pseudo random generators
    :param device: Device on which the code should be run.
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    """

    def __init__(
        self,
        policy: str | type[FedPolicy],
        env: Any,
        local_batch: int | tuple[int, int] = (60, 70),
        master_batch: int = 32,
        learning_rate: float | Schedule = 1e-3,
        gamma: float = 0.99,
        normalize_advantage: bool = True,
        advantage_eps: float = 1e-8,
        iw: str = "trajectory",
        iw_clip: float | None = 10.0,
        inner_loop: str = "scsg",
        credit: str = "joint",
        n_nodes: int | None = None,
        env_kwargs: dict[str, Any] | None = None,
        max_episode_steps: int | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        monitor_wrapper: bool = True,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            local_batch=local_batch,
            master_batch=master_batch,
            gamma=gamma,
            normalize_advantage=normalize_advantage,
            advantage_eps=advantage_eps,
            iw=iw,
            iw_clip=iw_clip,
            inner_loop=inner_loop,
            node_seeding="sequential",
            credit=credit,
            n_nodes=n_nodes,
            env_kwargs=env_kwargs,
            max_episode_steps=max_episode_steps,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            monitor_wrapper=monitor_wrapper,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
        )
        # Nothing is shared: the rule only measures the gradient distances, for the logs.
        self.personalization_strategy = NoPersonalization()
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        """The base's set-up; every node keeps all its layers (partition 0, nothing composed)."""
        super()._setup_model()
        self.personalization_strategy.setup(self.n_nodes, self._n_layers)
        if self._partition is None:
            self._partition = self.personalization_strategy.initial_partition()

    def _make_node_policies(self) -> list[FedPolicy]:
        """Node 0 is ``self.policy``; the others start as copies of it."""
        return [self.policy, *super()._make_node_policies()[1:]]

    def _update_learning_rates(self) -> None:
        rate = self.lr_schedule(self._current_progress_remaining)
        for node in self.node_policies:
            update_learning_rate(node.optimizer, rate)
        self.logger.record("train/learning_rate", rate)

    def server_update(self, local: LocalRound) -> None:
        """
        Per node: its own SVRPG inner loop from its own mu_n, on its own env (no aggregation).

        :param local: The nodes' record of the epoch.
        """
        local = self._receive(local)
        decision = self.personalization_strategy(local.gradients)  # distances only, for the logs
        steps: list[MasterStep] = []
        for row, node in enumerate(local.nodes):
            policy = self.node_policies[node]
            self._snapshot_policy.load_state_dict(policy.state_dict())
            n_steps = self._master.sample_length(self._rng, self._epoch_local_batch, self.master_batch)
            steps += self._master.run(
                policy,
                self._snapshot_policy,
                policy.optimizer,
                local.gradients[row],
                n_steps,
                self._node_sampler(node, policy),
                self._master_step_hook,
                where=f"node {node} (epoch {self._n_epochs})",
                node=node,
            )
        loops = [sum(1 for step in steps if step.node == node) for node in local.nodes]
        self._log_epoch(local, decision, steps, float(np.mean(loops)))

    def _node_sampler(self, node: int, policy: FedPolicy) -> Callable[[], TraceBatch]:
        def sample() -> TraceBatch:
            assert self.env is not None
            return self._sample_batch(self.env.node_vec_env(node, self.master_batch), policy)

        return sample
