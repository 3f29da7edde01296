"""What crosses the wire (and what a client keeps in ``context.state``), as Flower records.

Every conversion is exact: tensors travel as their raw bytes (dtype and shape kept), floats as
protobuf doubles, so a value read back equals the value written.

==================================  ===============================================================
``ArrayRecord``                      a ``state_dict`` (:func:`state_dict_to_record`), one flat tensor
                                     such as mu_n (:func:`tensor_to_record`), an optimizer's tensors
``ConfigRecord``                     a :class:`~sagin_envs.federation.NodeStatistics`
                                     (:func:`statistics_to_record`), an optimizer's hyperparameters
==================================  ===============================================================
"""

from __future__ import annotations

import json
from collections import OrderedDict
from typing import Any

import numpy as np
import torch as th
from flwr.app import Array, ArrayRecord, ConfigRecord

from sagin_envs.federation import NodeStatistics

#: Key of the single tensor in :func:`tensor_to_record`.
TENSOR_KEY = "tensor"
#: Key of the JSON param groups in :func:`optimizer_to_records`.
PARAM_GROUPS_KEY = "param_groups"


def _array(tensor: th.Tensor | np.ndarray) -> Array:
    if isinstance(tensor, th.Tensor):
        tensor = tensor.detach().cpu().numpy()
    # not np.ascontiguousarray: it turns 0-d arrays (Adam's "step") into shape (1,)
    return Array(np.array(tensor, order="C", copy=True))


def _tensor(array: Array) -> th.Tensor:
    return th.from_numpy(np.array(array.numpy(), copy=True))


def state_dict_to_record(state_dict: dict[str, th.Tensor]) -> ArrayRecord:
    """
    A module's ``state_dict`` as an ``ArrayRecord`` (same keys, same order).

    :param state_dict: Parameter name -> tensor.
    :return: The record.
    """
    record = ArrayRecord()
    for name, tensor in state_dict.items():
        record[name] = _array(tensor)
    return record


def record_to_state_dict(record: ArrayRecord) -> OrderedDict[str, th.Tensor]:
    """
    The inverse of :func:`state_dict_to_record`.

    :param record: The record.
    :return: Parameter name -> CPU tensor (own memory, writable).
    """
    return OrderedDict((name, _tensor(array)) for name, array in record.items())


def tensor_to_record(tensor: th.Tensor, key: str = TENSOR_KEY) -> ArrayRecord:
    """
    One tensor (e.g. the flat gradient mu_n) as an ``ArrayRecord``.

    :param tensor: The tensor.
    :param key: Its key in the record.
    :return: The record.
    """
    return ArrayRecord({key: _array(tensor)})


def record_to_tensor(record: ArrayRecord, key: str = TENSOR_KEY) -> th.Tensor:
    """
    The inverse of :func:`tensor_to_record`.

    :param record: The record.
    :param key: The tensor's key.
    :return: The tensor (CPU).
    """
    return _tensor(record[key])


def optimizer_to_records(optimizer: th.optim.Optimizer) -> tuple[ArrayRecord, ConfigRecord]:
    """
    An optimizer's ``state_dict()``: its per-parameter tensors and its param groups.

    Tensors go to an ``ArrayRecord`` under ``"{param}.{name}"``; the param groups (floats,
    bools, None, tuples) to a ``ConfigRecord`` as one JSON string, since a ConfigRecord has no None.

    :param optimizer: The optimizer (Adam, SGD...).
    :return: (tensors, param groups).
    """
    state = optimizer.state_dict()
    tensors = ArrayRecord()
    scalars: dict[str, Any] = {}
    for param, values in state["state"].items():
        for name, value in values.items():
            key = f"{param}.{name}"
            if isinstance(value, th.Tensor):
                tensors[key] = _array(value)
            else:
                scalars[key] = value
    groups = {"param_groups": state["param_groups"], "scalars": scalars}
    return tensors, ConfigRecord({PARAM_GROUPS_KEY: json.dumps(groups)})


def records_to_optimizer_state(tensors: ArrayRecord, groups: ConfigRecord) -> dict[str, Any]:
    """
    The inverse of :func:`optimizer_to_records`: a dict for ``optimizer.load_state_dict``.

    :param tensors: The per-parameter tensors.
    :param groups: The param groups.
    :return: The optimizer's ``state_dict``.
    """
    data = json.loads(str(groups[PARAM_GROUPS_KEY]))
    state: dict[int, dict[str, Any]] = {}
    for key, array in tensors.items():
        param, name = key.split(".", 1)
        state.setdefault(int(param), {})[name] = _tensor(array)
    for key, value in data["scalars"].items():
        param, name = key.split(".", 1)
        state.setdefault(int(param), {})[name] = value
    for group in data["param_groups"]:
        # JSON has no tuples; optimizers compare and unpack betas as given
        for name, value in group.items():
            if isinstance(value, list) and name != "params":
                group[name] = tuple(value)
    return {"state": dict(sorted(state.items())), "param_groups": data["param_groups"]}


def statistics_to_record(statistics: NodeStatistics) -> ConfigRecord:
    """
    A node's report (:class:`~sagin_envs.federation.NodeStatistics`) as a ``ConfigRecord``.

    :param statistics: The report.
    :return: The record (floats, ints and float lists).
    """
    return ConfigRecord(
        {
            "mean": [float(v) for v in statistics.mean],
            "covariance": [float(v) for row in statistics.covariance for v in row],
            "fas_ratio": float(statistics.fas_ratio),
            "activation_rate": float(statistics.activation_rate),
            "n_samples": int(statistics.n_samples),
            "n_activation_samples": int(statistics.n_activation_samples),
        }
    )


def record_to_statistics(record: ConfigRecord) -> NodeStatistics:
    """
    The inverse of :func:`statistics_to_record` (validated by ``NodeStatistics`` itself).

    :param record: The record.
    :return: The report.
    """
    cov = [float(v) for v in record["covariance"]]  # type: ignore[union-attr]
    mean = [float(v) for v in record["mean"]]  # type: ignore[union-attr]
    return NodeStatistics(
        mean=(mean[0], mean[1]),
        covariance=((cov[0], cov[1]), (cov[2], cov[3])),
        fas_ratio=float(record["fas_ratio"]),  # type: ignore[arg-type]
        activation_rate=float(record["activation_rate"]),  # type: ignore[arg-type]
        n_samples=int(record["n_samples"]),  # type: ignore[arg-type]
        n_activation_samples=int(record["n_activation_samples"]),  # type: ignore[arg-type]
    )
