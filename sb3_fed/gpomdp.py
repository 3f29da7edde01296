"""The paper's node update: B traces, the GPOMDP gradient mu_n and the local step (Alg. 1 lines 9-11, Sec. IV.A).

:class:`GPOMDPEstimator` is the one implementation of the estimator of Eq. (localG),

    mu_n = 1/B sum_i g(tau_{n,i} | theta^R_n),   g(tau) = -grad sum_t A[t] log pi(a_t | s_t),

with A[t] the per-trajectory normalised reward-to-go; with ``credit="factored"`` (beyond the
paper, :mod:`sb3_fed.credit`) the components that change no state are credited with their own
slot's baselined reward instead. FedPG's nodes, IndependentSVRPG's nodes,
the SVRPG master (:mod:`sb3_fed.master`, through :meth:`GPOMDPEstimator.weights` and
:meth:`GPOMDPEstimator.surrogate`) and the Flower ``ClientApp`` all use it, so they cannot drift
apart.

Sampling of each node's batch runs under ``torch.random.fork_rng`` seeded with the node's torch
seed, so a node's traces depend only on its seeds and its policy, wherever it runs.

The local round has two code paths with the same mathematics:

- **batched** (``batched=True``, default, for the MLP policies :class:`~sb3_fed.stacked.StackedMLP`
  supports, e.g. the paper's 1024-512-256 Tanh network): all N nodes are sampled in one pass
  (:func:`~sb3_fed.node_sampling.sample_nodes`, a generator per node seeded with its torch seed),
  and the sampling pass's activations are reused by a hand-written backward, so no forward is
  computed twice. The traces are bit for bit those of the per-node path; the gradients differ
  from autograd's by the order of the sums (about 1e-7 of their scale);
- **per node with autograd**, for any other policy (custom features extractors, other layers).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch as th

from sb3_fed.common.step_sizes import update_learning_rate
from sb3_fed.credit import CreditAssignment, FactoredCredit, JointCredit, make_credit
from sb3_fed.estimators import check_finite, flat_grad, set_flat_grad
from sb3_fed.local_round import EpochPlan, LocalEstimator, LocalRound, NodeTask
from sb3_fed.node_sampling import sample_nodes
from sb3_fed.personalization import layer_index
from sb3_fed.rollout import TraceBatch, sample_traces
from sb3_fed.stacked import StackedMLP, TraceGrid, factored_loss_fn, gpomdp_loss_fn


def sample_batch(
    vec_env: Any,
    policy: Any,
    seeds: tuple[int, int],
    max_steps: int | None = None,
) -> TraceBatch:
    """
    Sample one trace per copy of ``vec_env`` with ``policy``, seeded by ``seeds`` alone (Alg. 1 lines 9-10, 16).

    :param vec_env: B copies of an env.
    :param policy: The sampling policy.
    :param seeds: (env reset seed, torch seed).
    :param max_steps: Cap on a trace's length, or None (the env spec's).
    :return: The traces, on the policy's device.
    """
    env_seed, torch_seed = seeds
    device = policy.device
    devices = [device] if device.type == "cuda" else []
    with th.random.fork_rng(devices=devices):
        th.manual_seed(torch_seed)
        return sample_traces(vec_env, policy, seed=env_seed, max_steps=max_steps, device=device)


def episodes_of(traces: TraceBatch) -> list[dict[str, Any]]:
    """:return: One SB3 episode-info dict ``{"r", "l"}`` per trace (plus ``"is_success"`` where reported)."""
    returns, lengths = traces.returns.tolist(), traces.lengths.tolist()
    episodes = [{"r": r, "l": int(k)} for r, k in zip(returns, lengths)]
    successes = getattr(traces, "successes", None)
    if successes is not None:
        for episode, success in zip(episodes, successes.tolist()):
            if not np.isnan(success):
                episode["is_success"] = bool(success)
    return episodes


class GPOMDPEstimator(LocalEstimator):
    """
    The paper's GPOMDP estimator with normalised reward-to-go, and the node's local step.

    :param gamma: Discount factor of the reward-to-go (not given in the paper; 0.99).
    :param normalize_advantage: Per-trajectory normalisation of the reward-to-go (the paper's advantage).
    :param advantage_eps: Added to the std in that normalisation.
    :param max_episode_steps: Cap on a trace's length, or None (the env spec's).
    :param local_update: Whether each node steps its local layers z < e_n along its own mu_n with
        its own optimizer (paper Sec. IV.A) right after computing it.
    :param credit: How the action's components share the credit (:mod:`sb3_fed.credit`): a
        :class:`~sb3_fed.credit.CreditAssignment` (default: the paper's joint credit).
    :param batched: Sample and differentiate all nodes in one batched pass where the policies allow
        it (see the module docstring); False: always the per-node autograd path.
    :param precision: ``"fp32"`` (default, exact up to summation order) or ``"bf16"`` for the
        batched path's matrix products (approximate; pays only on CPUs with native bfloat16).
    """

    name = "gpomdp"

    def __init__(
        self,
        gamma: float = 0.99,
        normalize_advantage: bool = True,
        advantage_eps: float = 1e-8,
        max_episode_steps: int | None = None,
        local_update: bool = True,
        credit: CreditAssignment | None = None,
        batched: bool = True,
        precision: str = "fp32",
    ):
        self.batched = bool(batched)
        self.precision = precision
        self._stacked: StackedMLP | None = None
        self.gamma = float(gamma)
        self.credit = JointCredit() if credit is None else credit
        self.normalize_advantage = bool(normalize_advantage)
        self.advantage_eps = float(advantage_eps)
        self.max_episode_steps = max_episode_steps
        self.local_update = bool(local_update)

    # --- the estimator ----------------------------------------------------------------------

    def weights(self, traces: TraceBatch) -> th.Tensor:
        """:return: The coefficients of every component's log pi at every step, (K, B, T) (Sec. IV.A: A[t])."""
        return self.credit.weights(
            traces.rewards, traces.mask, self.gamma, self.normalize_advantage, self.advantage_eps
        )

    def log_probs(self, policy: Any, traces: TraceBatch) -> th.Tensor:
        """:return: log pi_k(a^k_t | s_t) of every component k under ``policy``, (K, B, T), differentiable."""
        return self.credit.log_probs(policy, traces)

    def surrogate(
        self,
        log_probs: th.Tensor,
        traces: TraceBatch,
        weights: th.Tensor | None = None,
        trace_weights: th.Tensor | None = None,
        step_weights: th.Tensor | None = None,
    ) -> th.Tensor:
        """
        1/B sum_i c_i L_i, whose gradient is mu (Eq. (localG)), or an importance-weighted form (Eq. (IW)).

        :param log_probs: :meth:`log_probs` of the traces under the policy to differentiate, (K, B, T).
        :param traces: The traces.
        :param weights: Their coefficients (default: :meth:`weights`), (K, B, T).
        :param trace_weights: Per-trace factors c_i (the master's trajectory importance weights), or None.
        :param step_weights: Per-step factors (per-step importance weights), (K, B, T), or None.
        :return: The scalar surrogate loss.
        """
        if weights is None:
            weights = self.weights(traces)
        if step_weights is not None:
            weights = weights * step_weights
        per_trace = self.credit.surrogate(log_probs, weights, traces.mask)
        if trace_weights is not None:
            per_trace = trace_weights * per_trace
        return per_trace.mean()

    def loss(self, policy: Any, traces: TraceBatch) -> th.Tensor:
        """:return: 1/B sum_i L_i at ``policy``, differentiable w.r.t. its parameters."""
        return self.surrogate(self.log_probs(policy, traces), traces)

    def gradient(self, policy: Any, traces: TraceBatch, where: str, epoch: int) -> tuple[th.Tensor, float]:
        """
        mu = 1/B sum_i g(tau_i | theta) of ``traces`` at ``policy`` (Eq. (localG)).

        :param policy: The policy at theta.
        :param traces: Traces (sampled at theta for the local gradient).
        :param where: Names the learner in error messages, e.g. ``"node 2"``.
        :param epoch: The epoch, for those messages.
        :return: The flat gradient and the loss.
        """
        loss = self.loss(policy, traces)
        check_finite(loss.detach(), f"{where}, stage 'local loss' (epoch {epoch})")
        gradient = flat_grad(loss, list(policy.parameters()))
        check_finite(gradient, f"{where}, stage 'local gradients' (epoch {epoch})")
        return gradient, float(loss.detach())

    def sample(self, vec_env: Any, policy: Any, seeds: tuple[int, int]) -> TraceBatch:
        """:return: One trace per copy of ``vec_env`` with ``policy``, seeded by ``seeds`` (see :func:`sample_batch`)."""
        return sample_batch(vec_env, policy, seeds, self.max_episode_steps)

    # --- the local round --------------------------------------------------------------------

    def local_round(self, tasks: Sequence[NodeTask], plan: EpochPlan) -> LocalRound:
        """
        Alg. 1 lines 9-11 and the local update at every node: sample B traces, mu_n, step z < e_n.

        :param tasks: One task per node (composed policy, B env copies, seeds).
        :param plan: The epoch's plan (B, e_n, the local learning rate).
        :return: The round's record, with the traces.
        """
        together = self._batchable(tasks)
        traces: list[Any] = [None] * len(tasks)
        gradients: list[Any] = [None] * len(tasks)
        losses: list[Any] = [None] * len(tasks)
        if together:
            batch_traces, batch_gradients, batch_losses = self._batched_gradients(
                [tasks[i] for i in together], plan.epoch
            )
            for row, i in enumerate(together):
                traces[i], gradients[i], losses[i] = (
                    batch_traces[row],
                    batch_gradients[row],
                    batch_losses[row],
                )
        for i, task in enumerate(tasks):  # the rest, node by node (autograd)
            if traces[i] is None:
                traces[i] = self.sample(task.vec_env, task.policy, task.seeds)
                gradients[i], losses[i] = self.gradient(
                    task.policy, traces[i], f"node {task.node}", plan.epoch
                )
        if self.local_update:
            for task, gradient in zip(tasks, gradients):
                self.step_local_layers(task.policy, gradient, task.partition, plan.local_learning_rate)
        return LocalRound(
            nodes=[task.node for task in tasks],
            gradients=th.stack(list(gradients)),
            losses=np.asarray(losses, dtype=np.float64),
            total_rewards=np.asarray([float(batch.returns.mean()) for batch in traces]),
            n_traces=plan.n_traces,
            traces_sampled=sum(batch.n_traces for batch in traces),
            steps_sampled=sum(batch.n_steps for batch in traces),
            episodes=[episode for batch in traces for episode in episodes_of(batch)],
            traces=traces,
        )

    def _batchable(self, tasks: Sequence[NodeTask]) -> list[int]:
        """The tasks the batched pass takes; the others go node by node.

        A wrapper (e.g. a random-action fault's) is not the network it wraps: it samples otherwise,
        so only its node leaves the batch. Each node's seeds are its own, so the split changes no
        draw, and a node's gradient is the same in a batch of one or of five (as on a Flower client).
        """
        if not self.batched or not isinstance(self.credit, JointCredit | FactoredCredit):
            return []
        return [
            i
            for i, task in enumerate(tasks)
            if isinstance(task.policy, th.nn.Module) and StackedMLP.supports(task.policy)
        ]

    def _batched_gradients(
        self, tasks: Sequence[NodeTask], epoch: int
    ) -> tuple[list[TraceBatch], th.Tensor, list[float]]:
        """All nodes' traces and mu_n in one batched pass (see the module docstring)."""
        policies = [task.policy for task in tasks]
        for policy in policies:
            policy.set_training_mode(False)
        if self._stacked is None or self._stacked.n_nodes != len(policies):
            self._stacked = StackedMLP(policies, precision=self.precision)
        else:
            self._stacked.load(policies)
        stacked = self._stacked
        traces, activations = sample_nodes(
            [task.vec_env for task in tasks], stacked, [task.seeds for task in tasks], self.max_episode_steps
        )
        n_traces = traces[0].n_traces
        grid = TraceGrid.from_traces(traces, n_steps=activations.n_rows // n_traces)
        # per node: the credit's baselines are over that node's own batch
        weights = th.stack(
            [
                self.credit.weights(
                    grid.rewards[n], grid.mask[n], self.gamma, self.normalize_advantage, self.advantage_eps
                )
                for n in range(len(tasks))
            ]
        )
        if isinstance(self.credit, FactoredCredit):
            loss_fn = factored_loss_fn(stacked.action_dist, grid.actions, weights, grid.mask)
        else:
            loss_fn = gpomdp_loss_fn(stacked.action_dist, grid.actions, weights[:, 0], grid.mask)
        gradients, losses = stacked.gradients(activations, loss_fn)
        for row, task in enumerate(tasks):
            check_finite(losses[row], f"node {task.node}, stage 'local loss' (epoch {epoch})")
            check_finite(gradients[row], f"node {task.node}, stage 'local gradients' (epoch {epoch})")
        return traces, gradients, [float(loss) for loss in losses]

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_stacked"] = None  # a cache of the nodes' parameters, rebuilt on use
        return state

    @staticmethod
    def step_local_layers(policy: Any, gradient: th.Tensor, partition: int, learning_rate: float) -> None:
        """
        Sec. IV.A (not in Alg. 1): the node steps its local layers z < e_n along mu_n with its own optimizer.

        :param policy: The node's policy (a FedPolicy, with ``layer_groups()`` and an optimizer).
        :param gradient: Its mu_n.
        :param partition: e_n.
        :param learning_rate: The step size of this epoch.
        """
        keep = [layer < partition for layer in layer_index(policy, policy.layer_groups())]
        if not any(keep):
            return
        update_learning_rate(policy.optimizer, learning_rate)
        set_flat_grad(policy.parameters(), gradient, keep)
        policy.optimizer.step()
        policy.optimizer.zero_grad(set_to_none=True)

    # --- configuration (the Flower server sends it to its clients) ---------------------------

    def to_config(self) -> dict[str, Any]:
        """:return: The settings as flat config values (``max-episode-steps`` 0 for None)."""
        return {
            "gamma": self.gamma,
            "normalize-advantage": self.normalize_advantage,
            "advantage-eps": self.advantage_eps,
            "max-episode-steps": int(self.max_episode_steps or 0),
            "local-update": self.local_update,
            "credit": self.credit.rule,
        }

    @classmethod
    def from_config(cls, config: Mapping[str, Any], env: Any = None) -> GPOMDPEstimator:
        """
        :param config: What :meth:`to_config` wrote.
        :param env: The node's env, whose ``action_dynamics`` the factored credit needs.
        :return: The estimator.
        """
        steps = int(config["max-episode-steps"])
        return cls(
            gamma=float(config["gamma"]),
            normalize_advantage=bool(config["normalize-advantage"]),
            advantage_eps=float(config["advantage-eps"]),
            max_episode_steps=steps if steps > 0 else None,
            local_update=bool(config["local-update"]),
            credit=make_credit(str(config.get("credit", "joint")), env),
        )

    def __repr__(self) -> str:
        return (
            f"GPOMDPEstimator(gamma={self.gamma}, normalize_advantage={self.normalize_advantage}, "
            f"local_update={self.local_update}, credit={self.credit.rule!r})"
        )
