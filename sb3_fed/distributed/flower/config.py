"""The Flower run config of a FedPG federation: what ``[tool.flwr.app.config]`` holds.

Flower run configs are flat (str, int, float, bool), so the run is named by ``method``, ``budget``
and the seeds, with JSON strings for the rest:

=======================  =====================================================================
``method``               ``fedpg-ap``, ``fedpg-np`` or ``fedpg-fp`` (the GPOMDP methods)
``budget``               ``paper``, ``quick`` or ``test`` (:data:`~sb3_fed.experiments.grid.BUDGETS`)
``seed``                 the training seed (the server's generator, the nodes' sampling seeds)
``federation-seed``      seed of the hotspots (``make_federation``)
``overrides``            JSON object of :class:`~sb3_fed.experiments.grid.RunSpec` fields on top of the budget
``spec``                 JSON of a whole ``RunSpec.to_dict()``; when set, the four keys above are ignored
``num-server-rounds``    epochs (Flower rounds) to run; 0: until the spec's trace budget
``output-dir``           the server's folder (``model.zip``, ``metrics.csv``, ``flower.json``); "" for none
``join-timeout``         seconds the server waits for all N nodes to connect and report
``round-timeout``        seconds the server waits for the replies of a round
``torch-threads``        ``torch.set_num_threads`` of server and clients (bit-exact runs need equal counts)
``drop-out``             tests only: ``"PARTITION:ROUND,..."`` makes that client fail in that round
``aggregation``          the server's rule, a name of :data:`~sb3_fed.aggregation.AGGREGATIONS`
                         (``mean``, ``median``, ``fedpg_br``, ...); "" for the spec's (``mean``)
``aggregation-kwargs``   JSON object of the rule's parameters, e.g. ``{"trim": 1}``
``faults``               Byzantine clients, ``"PARTITION:FAULT,..."`` with a fault of
                         :data:`CLIENT_FAULTS` (``"1:sign_flip,2:random_noise"``); "" for the spec's
=======================  =====================================================================

With the spec's ``node_momentum`` (e.g. ``overrides = '{"node_momentum": 0.9}'``) each client
sends the momentum of its gradients, kept in its ``context.state`` between rounds, and a Byzantine
client corrupts that momentum, as in process.

A client may also be made Byzantine by its own SuperNode, ``--node-config "byzantine='sign_flip'"``
(the server is then not told). Either way the client corrupts what it sends
(:meth:`FlowerSettings.client_fault`); the colluding and omniscient attacks of
:mod:`sb3_fed.faults` need the other nodes' gradients, which no lone client has, and are refused.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from sb3_fed.aggregation import AGGREGATIONS, AggregationStrategy, make_aggregation
from sb3_fed.common.checks import check_non_negative_int, check_positive_float, check_positive_int
from sb3_fed.experiments.grid import RunSpec
from sb3_fed.faults import FAULTS, Fault, make_faults

#: Methods a Flower federation runs: the native estimator (local learners seed their own nodes).
FLOWER_METHODS = ("fedpg-ap", "fedpg-np", "fedpg-fp")

#: The faults a lone client can run: each needs only its own gradient (or its own sampling).
CLIENT_FAULTS = ("random_noise", "random_action", "sign_flip", "crash")
#: The faults it cannot, and why (they need gradients a client never sees).
COLLUDING_FAULTS = {
    "fedpg_attack": "its colluders share one mean and spread of their gradients (omniscient: of the "
    "honest ones); a lone client's spread is 0, so it would send its own gradient",
    "little_is_enough": "it sends the honest gradients' mean - z std, which only the server sees",
}

#: The defaults of every key (also those of the example app's pyproject.toml).
DEFAULT_RUN_CONFIG: dict[str, Any] = {
    "method": "fedpg-ap",
    "budget": "test",
    "seed": 0,
    "federation-seed": 0,
    "overrides": "",
    "spec": "",
    "num-server-rounds": 3,
    "output-dir": "",
    "join-timeout": 300.0,
    "round-timeout": 600.0,
    "torch-threads": 1,
    "drop-out": "",
    "aggregation": "",
    "aggregation-kwargs": "",
    "faults": "",
}


def _parse_drop_out(text: str) -> frozenset[tuple[int, int]]:
    pairs = set()
    for item in filter(None, (part.strip() for part in text.split(","))):
        try:
            partition, round_ = (int(value) for value in item.split(":"))
        except ValueError:
            raise ValueError(f"drop-out must look like 'PARTITION:ROUND,...', got {text!r}") from None
        pairs.add((partition, round_))
    return frozenset(pairs)


def check_client_fault(name: str, where: str) -> str:
    """
    :param name: A fault name for one Flower client.
    :param where: Where it was given (for the error), e.g. ``"faults (partition 2)"``.
    :return: The name, if a lone client can run it (:data:`CLIENT_FAULTS`).
    """
    if name in COLLUDING_FAULTS:
        raise ValueError(
            f"{where}: fault {name!r} cannot run on a Flower client: {COLLUDING_FAULTS[name]}; "
            f"a client runs one of {CLIENT_FAULTS} (run {name!r} in process with FedPG(faults=...))"
        )
    if name not in CLIENT_FAULTS:
        known = f"; {name!r} is not a fault of sb3_fed.faults" if name not in FAULTS else ""
        raise ValueError(f"{where}: fault must be one of {CLIENT_FAULTS}, got {name!r}{known}")
    return name


def _parse_faults(text: str) -> dict[int, str]:
    faults: dict[int, str] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        partition, sep, name = (value.strip() for value in item.partition(":"))
        if not sep or not partition.lstrip("-").isdigit() or not name:
            raise ValueError(f"faults must look like 'PARTITION:FAULT,...', got {text!r}")
        if int(partition) in faults:
            raise ValueError(f"faults names partition {partition} twice: {text!r}")
        faults[int(partition)] = name
    return faults


def faults_to_run_config(faults: Mapping[int, str]) -> str:
    """
    :param faults: Partition -> fault name.
    :return: The run config's ``faults`` string, ``"PARTITION:FAULT,..."`` (partitions ascending).
    """
    return ",".join(f"{int(partition)}:{name}" for partition, name in sorted(faults.items()))


def _spec_faults(spec: RunSpec) -> dict[int, str]:
    """The spec's ``faults`` ({node: name} or (node, name) pairs), once RunSpec has the field."""
    faults = getattr(spec, "faults", None) or {}
    items = faults.items() if isinstance(faults, Mapping) else faults
    return {int(node): str(name) for node, name in items}


def _json_object(name: str, text: str) -> dict[str, Any]:
    if not text:
        return {}
    value = json.loads(text)
    if not isinstance(value, dict):
        raise ValueError(f"{name} must be a JSON object, got {text!r}")
    return value


@dataclass(frozen=True)
class FlowerSettings:
    """
    A validated Flower run config (see the module docstring for the keys).

    :param spec: The run.
    :param num_rounds: Rounds to run, 0 for the spec's trace budget.
    :param output_dir: The server's output folder, or "" for none.
    :param join_timeout: Seconds to wait for the N nodes to connect and report.
    :param round_timeout: Seconds to wait for a round's replies.
    :param torch_threads: ``torch.set_num_threads`` on server and clients.
    :param drop_out: (partition, round) pairs in which that client fails (tests).
    :param aggregation: The server's aggregation rule, a name of :data:`~sb3_fed.aggregation.AGGREGATIONS`.
    :param aggregation_kwargs: Its parameters (``make_aggregation(aggregation, **aggregation_kwargs)``).
    :param faults: Partition -> fault name of :data:`CLIENT_FAULTS`: the Byzantine clients. Checked
        against what the rule tolerates, as ``FedPG(faults=...)`` is.
    """

    spec: RunSpec
    num_rounds: int = 3
    output_dir: str = ""
    join_timeout: float = 300.0
    round_timeout: float = 600.0
    torch_threads: int = 1
    drop_out: frozenset[tuple[int, int]] = field(default_factory=frozenset)
    aggregation: str = "mean"
    aggregation_kwargs: Mapping[str, Any] = field(default_factory=dict)
    faults: Mapping[int, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.spec.method not in FLOWER_METHODS:
            raise ValueError(
                f"method {self.spec.method!r} does not run on Flower; valid methods: {', '.join(FLOWER_METHODS)}"
            )
        check_non_negative_int("num_rounds", self.num_rounds)
        check_positive_int("torch_threads", self.torch_threads)
        for name in ("join_timeout", "round_timeout"):  # in seconds
            check_positive_float(name, getattr(self, name))
        if self.aggregation not in AGGREGATIONS:
            raise ValueError(f"aggregation must be one of {AGGREGATIONS}, got {self.aggregation!r}")
        strategy = self.make_aggregation()  # bad parameters fail here, not on the server
        for partition, name in self.faults.items():
            check_client_fault(name, f"faults (partition {partition})")
        # the node range, and more Byzantine clients than the rule tolerates, as FedPG(faults=...)
        make_faults(dict(self.faults), self.n_nodes, strategy)

    def make_aggregation(self) -> AggregationStrategy:
        """:return: A new instance of the server's aggregation rule."""
        return make_aggregation(self.aggregation, **self.aggregation_kwargs)

    def client_fault(self, partition: int, node_fault: str = "") -> Fault | None:
        """
        The fault of a client: its run config entry, or its SuperNode's ``byzantine`` node config.

        :param partition: The client's partition id.
        :param node_fault: Its node config's ``byzantine`` ("" for none).
        :return: A new instance of the fault, or None for an honest client.
        """
        name = self.faults.get(partition, "")
        if node_fault:
            check_client_fault(node_fault, f"node config byzantine (partition {partition})")
            if name and name != node_fault:
                raise ValueError(
                    f"partition {partition} is {name!r} in the run config's faults but "
                    f"{node_fault!r} in its node config's byzantine"
                )
            name = node_fault
        return FAULTS[name]() if name else None

    @property
    def n_nodes(self) -> int:
        """N, the SuperNodes the server waits for (the spec's ``n_hotspots``)."""
        return self.spec.n_hotspots

    def drops_out(self, partition: int, round_: int) -> bool:
        """Whether the client of ``partition`` is told to fail in ``round_`` (tests)."""
        return (partition, round_) in self.drop_out

    @classmethod
    def from_run_config(cls, run_config: Mapping[str, Any]) -> FlowerSettings:
        """
        Settings from a Flower ``context.run_config`` (missing keys take :data:`DEFAULT_RUN_CONFIG`).

        :param run_config: The run config.
        :return: The settings.
        """
        unknown = sorted(set(run_config) - set(DEFAULT_RUN_CONFIG))
        if unknown:
            raise ValueError(
                f"unknown run config keys {unknown}; valid keys: {', '.join(DEFAULT_RUN_CONFIG)}"
            )
        config = {**DEFAULT_RUN_CONFIG, **run_config}
        spec_data = _json_object("spec", str(config["spec"]))
        if spec_data:
            spec = RunSpec.from_dict(spec_data)
        else:
            changes = {
                "seed": int(config["seed"]),
                "federation_seed": int(config["federation-seed"]),
                **_json_object("overrides", str(config["overrides"])),
            }
            spec = RunSpec.from_budget(str(config["method"]), str(config["budget"]), **changes)
        aggregation = str(config["aggregation"]) or str(getattr(spec, "aggregation", "mean"))
        faults = _parse_faults(str(config["faults"])) if config["faults"] else _spec_faults(spec)
        return cls(
            spec=spec,
            num_rounds=int(config["num-server-rounds"]),
            output_dir=str(config["output-dir"]),
            join_timeout=float(config["join-timeout"]),
            round_timeout=float(config["round-timeout"]),
            torch_threads=int(config["torch-threads"]),
            drop_out=_parse_drop_out(str(config["drop-out"])),
            aggregation=aggregation,
            aggregation_kwargs=_json_object("aggregation-kwargs", str(config["aggregation-kwargs"])),
            faults=faults,
        )


def run_config_for(spec: RunSpec, **settings: Any) -> dict[str, Any]:
    """
    The run config of ``spec`` (as ``"spec"`` JSON) with other keys, e.g. ``num_server_rounds=5``.

    :param spec: The run.
    :param settings: Other keys, with ``_`` for ``-``.
    :return: A run config for :meth:`FlowerSettings.from_run_config` (or ``flwr run --run-config``).
    """
    config: dict[str, Any] = {"spec": json.dumps(spec.to_dict(), sort_keys=True)}
    for key, value in settings.items():
        name = key.replace("_", "-")
        if name not in DEFAULT_RUN_CONFIG:
            raise ValueError(f"unknown run config key {name!r}; valid keys: {', '.join(DEFAULT_RUN_CONFIG)}")
        config[name] = value
    return config
