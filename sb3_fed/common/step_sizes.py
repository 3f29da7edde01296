"""Step sizes per optimizer parameter group: a group may step a fixed multiple of the schedule's rate.

SB3 sets every group of an optimizer to the schedule's learning rate
(``stable_baselines3.common.utils.update_learning_rate``). A group that carries ``"lr_scale"``
(e.g. the state-independent phase logits of ``FedPolicy(phase_logits="constant",
phase_lr_scale=...)``) keeps that multiple of it here. The key is saved with the optimizer's
state, so a loaded model keeps its scales.
"""

from __future__ import annotations

import torch as th

#: the parameter-group key of the multiple of the schedule's rate (1 when absent)
LR_SCALE = "lr_scale"


def update_learning_rate(optimizer: th.optim.Optimizer, learning_rate: float) -> None:
    """
    Set every group's step size to ``learning_rate`` times its ``lr_scale`` (SB3's rule when none has one).

    :param optimizer: The optimizer.
    :param learning_rate: The schedule's rate.
    """
    for group in optimizer.param_groups:
        group["lr"] = learning_rate * group.get(LR_SCALE, 1.0)
