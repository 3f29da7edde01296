"""Callbacks for FedPG: SB3's ``BaseCallback`` plus five federated hook points.

FedPG calls the standard SB3 hooks: ``on_training_start``, ``on_rollout_start`` and
``on_rollout_end`` around the local sampling of each epoch, ``on_step`` **once per epoch**
(after the global update, so ``EvalCallback`` evaluates and ``CheckpointCallback`` saves a
consistent model; their ``eval_freq`` / ``save_freq`` therefore count epochs), and
``on_training_end``. A :class:`FedCallback` also gets, in the order of Algorithm 1:

============================  ==========================================  =================================
hook                          data                                        fields read back by FedPG
============================  ==========================================  =================================
``on_local_gradients(data)``  :class:`LocalGradientsData`                 ``gradients`` (N, D)
``on_personalization(data)``  :class:`~sb3_fed.personalization.PersonalizationResult`  ``partition`` (N,)
``on_aggregation(data)``      :class:`AggregationData`                    ``mu`` (D,)
``on_master_step(data)``      :class:`~sb3_fed.master.MasterStep`         (none)
``on_epoch_end(data)``        :class:`EpochData`                          return False to stop training
============================  ==========================================  =================================

A hook may replace the fields listed (e.g. ``data.mu = my_robust_mean(data.gradients)``) to
plug in a custom rule; strategy objects (:mod:`sb3_fed.personalization`,
:mod:`sb3_fed.aggregation`) are the other way to do it. :class:`FedCallbackList` forwards every
hook to its children; a plain SB3 ``CallbackList`` is searched too.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EventCallback, ProgressBarCallback

FED_HOOKS = ("on_local_gradients", "on_personalization", "on_aggregation", "on_master_step", "on_epoch_end")


@dataclass
class LocalGradientsData:
    """
    The local gradients of one epoch (Alg. 1 line 11, Eq. (localG)).

    :param epoch: Epoch index c (1-based).
    :param gradients: mu_n, shape (N, D), loss-gradient convention (the paper's g); replace to change them.
    :param losses: Local surrogate loss of each node, shape (N,).
    :param total_rewards: Mean total reward of each node's traces, shape (N,).
    :param n_traces: Traces each node sampled (B of the epoch).
    :param partition: e_n used in this epoch, shape (N,).
    :param parameter_names: Names of the parameters, in the order of the flat vectors.
    """

    epoch: int
    gradients: th.Tensor
    losses: np.ndarray
    total_rewards: np.ndarray
    n_traces: int
    partition: np.ndarray
    parameter_names: list[str] = field(default_factory=list)


@dataclass
class AggregationData:
    """
    The aggregation of one epoch (Alg. 1 line 13).

    :param epoch: Epoch index c.
    :param gradients: mu_n, shape (N, D).
    :param mu: The aggregated gradient, shape (D,); replace it to use another rule.
    """

    epoch: int
    gradients: th.Tensor
    mu: th.Tensor


@dataclass
class EpochData:
    """
    The end of one epoch.

    :param epoch: Epoch index c.
    :param metrics: The values logged for this epoch (logger key -> value).
    :param num_traces: ``model.num_traces`` after the epoch.
    :param num_timesteps: ``model.num_timesteps`` after the epoch.
    """

    epoch: int
    metrics: dict[str, Any]
    num_traces: int
    num_timesteps: int


class FedCallback(BaseCallback):
    """
    Base class for callbacks that use FedPG's hook points (see the module docstring).

    Override the private methods (``_on_local_gradients`` ...), as with SB3's ``_on_step``;
    ``_on_step`` defaults to doing nothing, so a FedCallback need not define it.

    :param verbose: Verbosity level: 0 for no output, 1 for info messages, 2 for debug messages.
    """

    def on_local_gradients(self, data: LocalGradientsData) -> None:
        """Called once the N local gradients of the epoch are computed."""
        self._on_local_gradients(data)

    def on_personalization(self, data: Any) -> None:
        """Called with the personalisation decision (a ``PersonalizationResult``)."""
        self._on_personalization(data)

    def on_aggregation(self, data: AggregationData) -> None:
        """Called with the aggregated gradient mu."""
        self._on_aggregation(data)

    def on_master_step(self, data: Any) -> None:
        """Called after every inner step of the master (a ``MasterStep``)."""
        self._on_master_step(data)

    def on_epoch_end(self, data: EpochData) -> bool:
        """Called at the end of every epoch; return False to stop training."""
        result = self._on_epoch_end(data)
        return True if result is None else bool(result)

    def _on_local_gradients(self, data: LocalGradientsData) -> None:
        pass

    def _on_personalization(self, data: Any) -> None:
        pass

    def _on_aggregation(self, data: AggregationData) -> None:
        pass

    def _on_master_step(self, data: Any) -> None:
        pass

    def _on_epoch_end(self, data: EpochData) -> bool | None:
        return True

    def _on_step(self) -> bool:
        return True


class FedCallbackList(CallbackList, FedCallback):
    """
    A ``CallbackList`` that also forwards the FedPG hooks to its children (those that have them).

    :param callbacks: The callbacks, called in order.
    """

    def _on_local_gradients(self, data: LocalGradientsData) -> None:
        for callback in self.callbacks:
            dispatch(callback, "on_local_gradients", data)

    def _on_personalization(self, data: Any) -> None:
        for callback in self.callbacks:
            dispatch(callback, "on_personalization", data)

    def _on_aggregation(self, data: AggregationData) -> None:
        for callback in self.callbacks:
            dispatch(callback, "on_aggregation", data)

    def _on_master_step(self, data: Any) -> None:
        for callback in self.callbacks:
            dispatch(callback, "on_master_step", data)

    def _on_epoch_end(self, data: EpochData) -> bool:
        keep_going = True
        for callback in self.callbacks:
            keep_going = dispatch(callback, "on_epoch_end", data) and keep_going
        return keep_going


def dispatch(callback: BaseCallback | None, hook: str, data: Any) -> bool:
    """
    Call FedPG hook ``hook`` on ``callback`` and, for SB3 containers, on their children.

    :param callback: Any SB3 callback.
    :param hook: One of :data:`FED_HOOKS`.
    :param data: The hook's data.
    :return: False if an ``on_epoch_end`` asked to stop, True otherwise.
    """
    if callback is None:
        return True
    if isinstance(callback, FedCallback):
        result = getattr(callback, hook)(data)
        return result is not False
    if isinstance(callback, CallbackList):
        keep_going = True
        for child in callback.callbacks:
            keep_going = dispatch(child, hook, data) and keep_going
        return keep_going
    if isinstance(callback, EventCallback):
        return dispatch(callback.callback, hook, data)
    return True


class FedProgressBarCallback(ProgressBarCallback):
    """
    The progress bar of ``learn(progress_bar=True)``: counts traces when ``total_traces`` is the
    budget, env steps otherwise (SB3's bar counts ``on_step`` calls, which are epochs here).
    """

    def _on_training_start(self) -> None:
        total_traces = self.locals.get("total_traces")
        self._unit_traces = total_traces is not None
        if self._unit_traces:
            total = total_traces - self.model.num_traces  # type: ignore[attr-defined]
        else:
            total = self.locals["total_timesteps"] - self.model.num_timesteps
        self._last = self._count()
        self.pbar = self._make_bar(total)

    def _make_bar(self, total: int) -> Any:
        from stable_baselines3.common.callbacks import tqdm

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # tqdm.rich's "experimental" warning, as SB3 silences it
            return tqdm(total=total, unit="traces" if self._unit_traces else "steps")

    def _count(self) -> int:
        return int(self.model.num_traces if self._unit_traces else self.model.num_timesteps)  # type: ignore[attr-defined]

    def _on_step(self) -> bool:
        count = self._count()
        self.pbar.update(count - self._last)
        self._last = count
        return True
