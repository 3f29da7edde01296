"""The UAV node as a Flower ``ClientApp``: Alg. 1 lines 4-11 and its local update, on its own env.

A SuperNode with ``partition-id`` n runs node n. It builds its hotspot from the run config
(the same ``make_run_federation(spec)`` as the in-process run, so node n is the same hotspot),
and keeps its personalised policy and its optimizer in ``context.state`` between rounds:

- ``query.join``: compute its :class:`~sagin_envs.federation.NodeStatistics` (the very
  episodes ``Federation.node_statistics()`` simulates for node n) and reply with them.
- ``train``: on its first round, start its policy as a copy of the global one it receives (the
  initial global policy) with a fresh optimizer; then compose (own layers z < e_n, global ones otherwise), sample B traces seeded by
  :func:`~sb3_fed.seeding.node_sample_seeds` ``(seed, n, round)``, compute mu_n (GPOMDP),
  step its local layers z < e_n along mu_n, save its state, reply with mu_n, the loss and the
  traces' returns and lengths.

A Byzantine client (run config ``faults``, or its SuperNode's ``byzantine`` node config) runs the
same round, then sends what its fault makes of mu_n (:func:`corrupt_gradient`); a ``crash`` client
raises instead of replying (before its round: nothing it computed would reach the server), so the
server leaves it out; a ``random_action`` client samples with
:class:`~sb3_fed.faults.RandomActionPolicy`. Otherwise its own state is updated as an honest
node's is, as in process (``FedPG(faults=...)``).

Nothing the server does not send is assumed: the partition, B, the round, the seed, the learning
rate and the estimator's settings come with every message, from the server's model.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch as th
from flwr.app import ArrayRecord, ConfigRecord, Context, Message, MetricRecord, RecordDict
from flwr.clientapp import ClientApp

from sagin_envs.federation import NodeStatistics
from sb3_fed.distributed.flower.config import FlowerSettings
from sb3_fed.distributed.flower.records import (
    optimizer_to_records,
    record_to_state_dict,
    record_to_tensor,
    records_to_optimizer_state,
    state_dict_to_record,
    statistics_to_record,
    tensor_to_record,
)
from sb3_fed.experiments.models import policy_kwargs
from sb3_fed.experiments.runner import make_run_federation
from sb3_fed.faults import Crash, Fault, RandomActionPolicy
from sb3_fed.fedpg.policies import FedPolicy, policy_aliases
from sb3_fed.gpomdp import GPOMDPEstimator
from sb3_fed.local_round import EpochPlan, NodeTask
from sb3_fed.node_momentum import NodeMomentum
from sb3_fed.personalization import compose_
from sb3_fed.rollout import TraceBatch
from sb3_fed.seeding import node_sample_seeds

#: Message types (``query.join`` is the join round, ``train`` one epoch).
JOIN, TRAIN = "query.join", "train"
#: ``context.state`` keys of the node's own policy and optimizer.
STATE_POLICY, STATE_OPTIMIZER, STATE_OPTIMIZER_GROUPS = (
    "node.policy",
    "node.optimizer",
    "node.optimizer.groups",
)
#: ``context.state`` key of the node's momentum m_n (``node_momentum``).
STATE_MOMENTUM = "node.momentum"
#: Node config key that makes a SuperNode's client Byzantine (a name of ``CLIENT_FAULTS``).
BYZANTINE = "byzantine"
#: Stream of the clients' attack generators, apart from every sampling seed (``node_sample_seeds``).
CLIENT_FAULT_STREAM = 0xB12A
#: The policy every GPOMDP method of the experiment grid uses (``build_model``).
POLICY = "HybridMlpPolicy"


class DroppedOut(RuntimeError):
    """Raised by a client told to fail in a round (``drop-out``, tests only)."""


class Crashed(RuntimeError):
    """Raised by a client whose fault sends nothing (``crash``): the server leaves it out of the round."""


def fault_generator(seed: int, partition: int, round_: int) -> th.Generator:
    """
    The attack's random generator of client ``partition`` in round ``round_``: seeded from
    (seed, partition, round) alone, so a run repeats and two Byzantine clients draw independently.

    :param seed: The run's node seed.
    :param partition: n.
    :param round_: The epoch c.
    :return: A CPU generator.
    """
    state = np.random.SeedSequence([CLIENT_FAULT_STREAM, seed, partition, round_]).generate_state(1)[0]
    return th.Generator().manual_seed(int(state))


def corrupt_gradient(fault: Fault, gradient: th.Tensor, generator: th.Generator) -> th.Tensor | None:
    """
    What a lone Byzantine client sends in place of mu_n: ``fault.corrupt`` with itself as the only
    faulty node and no honest gradients (it sees none).

    :param fault: Its fault (one of ``CLIENT_FAULTS``).
    :param gradient: Its true mu_n, shape (D,).
    :param generator: :func:`fault_generator` of this client and round.
    :return: What it sends, shape (D,), or None: nothing.
    """
    sent = fault.corrupt(gradient[None], gradient[:0], generator)
    return None if sent is None else sent[0].to(gradient.dtype)


#: The estimator's settings travel in every train message (``GPOMDPEstimator.to_config``).
Estimator = GPOMDPEstimator


class UAVNode:
    """
    Node n of a run: its hotspot, its policy's architecture and its report.

    :param settings: The run's settings (the spec names the federation and the network).
    :param partition_id: n, in [0, N - 1].
    """

    def __init__(self, settings: FlowerSettings, partition_id: int):
        if not 0 <= partition_id < settings.n_nodes:
            raise ValueError(
                f"partition-id {partition_id} is outside [0, {settings.n_nodes - 1}] for a run of "
                f"{settings.n_nodes} nodes (n_hotspots)"
            )
        self.settings = settings
        self.partition_id = partition_id
        # Every node builds the same federation from the run's seed and uses only its own hotspot
        self.federation = make_run_federation(settings.spec)
        single = self.federation.make_env(partition_id)
        self.observation_space, self.action_space = single.observation_space, single.action_space
        self.env = single  # kept for what the env declares (the factored credit's action_dynamics)

    def make_policy(self, learning_rate: float) -> FedPolicy:
        """A policy of the run's architecture (as ``build_model`` makes it: the spec's network, head,
        phase vector and optimizer settings), on the CPU."""
        policy_class = policy_aliases[POLICY]
        policy = policy_class(
            self.observation_space,
            self.action_space,
            lambda _: learning_rate,
            **policy_kwargs(self.settings.spec),
        )
        return policy.to("cpu")  # type: ignore[return-value]

    def statistics(self) -> NodeStatistics:
        """The node's report: the episodes ``Federation.node_statistics()`` runs for this node."""
        return self.federation.node_report(self.partition_id)

    def task(self, policy: FedPolicy, partition: int, n_traces: int, round_: int, seed: int) -> NodeTask:
        """Node n's task of epoch ``round_``, with the seeds FedPG(node_seeding="per_node") gives it."""
        return NodeTask(
            node=self.partition_id,
            partition=partition,
            policy=policy,
            vec_env=self.federation.make_vec_env(self.partition_id, n_traces),
            seeds=node_sample_seeds(seed, self.partition_id, round_),
        )


def _restore(node: UAVNode, context: Context, global_state: Mapping[str, th.Tensor], lr: float) -> FedPolicy:
    """The node's policy and optimizer from ``context.state`` (a copy of the global policy the first time)."""
    policy = node.make_policy(lr)
    state = context.state
    if STATE_POLICY in state.array_records:
        policy.load_state_dict(record_to_state_dict(state.array_records[STATE_POLICY]))
        policy.optimizer.load_state_dict(
            records_to_optimizer_state(
                state.array_records[STATE_OPTIMIZER], state.config_records[STATE_OPTIMIZER_GROUPS]
            )
        )
    else:
        policy.load_state_dict(global_state)
    return policy


def _save(policy: FedPolicy, context: Context) -> None:
    tensors, groups = optimizer_to_records(policy.optimizer)
    context.state[STATE_POLICY] = state_dict_to_record(policy.state_dict())
    context.state[STATE_OPTIMIZER] = tensors
    context.state[STATE_OPTIMIZER_GROUPS] = groups


def node_momentum(gradient: th.Tensor, beta: float, context: Context) -> th.Tensor:
    """
    What the node sends with ``node_momentum``: m_n = beta m_n + (1 - beta) mu_n, its last m_n kept
    in ``context.state`` (mu_n itself the first time), by the very code of the in-process
    :class:`~sb3_fed.node_momentum.NodeMomentum`.

    :param gradient: mu_n, shape (D,).
    :param beta: The spec's ``node_momentum``, in (0, 1).
    :param context: The client's context (its state keeps m_n between rounds).
    :return: m_n, shape (D,).
    """
    momentum = NodeMomentum(beta)
    momentum.setup(1)
    if STATE_MOMENTUM in context.state.array_records:
        momentum.buffers = record_to_tensor(context.state.array_records[STATE_MOMENTUM])[None].to(
            gradient.dtype
        )
        momentum.started[0] = True
    sent = momentum(gradient[None], [0])[0]
    context.state[STATE_MOMENTUM] = tensor_to_record(sent)
    return sent


def local_round(
    node: UAVNode,
    policy: FedPolicy,
    global_policy: FedPolicy,
    partition: int,
    n_traces: int,
    round_: int,
    seed: int,
    estimator: GPOMDPEstimator,
    learning_rate: float,
    acts_randomly: bool = False,
) -> tuple[th.Tensor, float, TraceBatch]:
    """
    One epoch at node n: compose (Alg. 1 lines 4-8), then the estimator's local round (lines 9-11
    and the local update), the very code of the in-process FedPG.

    :param node: The node.
    :param policy: Its policy theta^R_n (updated in place).
    :param global_policy: The global policy theta^L of this epoch.
    :param partition: e_n: layers z < e_n stay the node's own.
    :param n_traces: B.
    :param round_: The epoch c.
    :param seed: The run's node seed.
    :param estimator: The estimator, with the server's settings.
    :param learning_rate: The local step size of this epoch.
    :param acts_randomly: The random-action fault: sample with uniformly random actions
        (:class:`~sb3_fed.faults.RandomActionPolicy`), then compute mu_n from those traces.
    :return: mu_n, the local loss and the traces.
    """
    compose_(policy, global_policy, policy.layer_groups(), partition)
    task = node.task(policy, partition, n_traces, round_, seed)
    if acts_randomly:  # a hardware fault, as in process: the local update still steps ``policy``
        task.policy = RandomActionPolicy(policy)
    plan = EpochPlan(
        epoch=round_,
        n_traces=n_traces,
        partition=np.asarray([partition]),
        local_learning_rate=learning_rate,
        progress_remaining=float("nan"),  # unused by the GPOMDP round
    )
    try:
        record = estimator.local_round([task], plan)
    finally:
        task.vec_env.close()
    assert record.traces is not None
    return record.gradients[0], float(record.losses[0]), record.traces[0]


def _partition_id(context: Context, settings: FlowerSettings) -> int:
    if "partition-id" not in context.node_config:
        raise ValueError(
            "this SuperNode has no partition-id: start it with "
            f"--node-config 'partition-id=N num-partitions={settings.n_nodes}'"
        )
    partition_id = int(context.node_config["partition-id"])
    partitions = context.node_config.get("num-partitions")
    if partitions is not None and int(partitions) != settings.n_nodes:
        raise ValueError(
            f"num-partitions={partitions} in the node config, but the run has {settings.n_nodes} nodes"
        )
    return partition_id


def make_client_app(overrides: Mapping[str, Any] | None = None) -> ClientApp:
    """
    The UAV ``ClientApp``; ``overrides`` take precedence over ``context.run_config``.

    ``flwr run`` passes the run config in the context; ``run_simulation`` cannot, so
    :func:`~sb3_fed.distributed.flower.simulation.run_flower_simulation` passes it here.

    :param overrides: Run config keys (see :mod:`sb3_fed.distributed.flower.config`).
    :return: The ClientApp.
    """
    fixed = dict(overrides or {})
    client_app = ClientApp()

    def setup(context: Context) -> tuple[FlowerSettings, UAVNode]:
        settings = FlowerSettings.from_run_config({**context.run_config, **fixed})
        th.set_num_threads(settings.torch_threads)
        return settings, UAVNode(settings, _partition_id(context, settings))

    def node_fault(context: Context, settings: FlowerSettings, partition: int) -> Fault | None:
        return settings.client_fault(partition, str(context.node_config.get(BYZANTINE, "")))

    @client_app.query("join")
    def join(message: Message, context: Context) -> Message:
        settings, node = setup(context)
        node_fault(context, settings, node.partition_id)  # a bad byzantine flag fails the join
        content = RecordDict(
            {
                "statistics": statistics_to_record(node.statistics()),
                "node": ConfigRecord({"partition-id": node.partition_id}),
            }
        )
        return Message(content, reply_to=message)

    @client_app.train()
    def train(message: Message, context: Context) -> Message:
        settings, node = setup(context)
        config = message.content.config_records["config"]
        round_ = int(config["round"])
        if settings.drops_out(node.partition_id, round_):
            raise DroppedOut(
                f"node {node.partition_id} drops out of round {round_} (drop-out in the run config)"
            )
        fault = node_fault(context, settings, node.partition_id)
        if isinstance(fault, Crash):  # sends nothing, so nothing it would compute reaches the server
            raise Crashed(f"node {node.partition_id} crashed in round {round_} (its fault)")
        lr = float(config["local-lr"])
        estimator = GPOMDPEstimator.from_config(config, node.env)
        global_state = record_to_state_dict(message.content.array_records["global"])
        global_policy = node.make_policy(lr)
        global_policy.load_state_dict(global_state)
        policy = _restore(node, context, global_state, lr)
        gradient, loss, traces = local_round(
            node,
            policy,
            global_policy,
            int(config["partition"]),
            int(config["local-batch"]),
            round_,
            int(config["seed"]),
            estimator,
            lr,
            acts_randomly=fault is not None and fault.acts_randomly,
        )
        _save(policy, context)
        if settings.spec.node_momentum:  # the node's momentum, before its fault acts, as in process
            gradient = node_momentum(gradient, settings.spec.node_momentum, context)
        if fault is not None:
            gradient = corrupt_gradient(
                fault, gradient, fault_generator(int(config["seed"]), node.partition_id, round_)
            )
            if gradient is None:
                raise Crashed(f"node {node.partition_id}: {fault!r} sends nothing in round {round_}")
        content = RecordDict(
            {
                "gradient": tensor_to_record(gradient),
                "traces": ArrayRecord(
                    {
                        "returns": tensor_to_record(traces.returns)["tensor"],
                        "lengths": tensor_to_record(traces.lengths)["tensor"],
                    }
                ),
                "metrics": MetricRecord(
                    {
                        "partition-id": node.partition_id,
                        "loss": loss,
                        "total-reward": float(traces.returns.mean()),
                        "n-traces": int(traces.n_traces),
                        "n-steps": int(traces.n_steps),
                    }
                ),
            }
        )
        return Message(content, reply_to=message)

    return client_app


#: The ClientApp of ``flwr run`` (``[tool.flwr.app.components] clientapp``).
app = make_client_app()

__all__ = [
    "BYZANTINE",
    "Crashed",
    "DroppedOut",
    "Estimator",
    "UAVNode",
    "app",
    "corrupt_gradient",
    "fault_generator",
    "local_round",
    "make_client_app",
    "node_momentum",
]
