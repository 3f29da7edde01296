"""A small SAGIN federation and FedPG model that the FedPG tests share (fast, seeded)."""

from __future__ import annotations

import io
from typing import Any

import numpy as np

import sagin_envs
from sb3_fed import FedPG

#: hotspots of 2 users, 4 RIS elements of 3 levels, 3 slots
SMALL = dict(n_users=2, n_elements=4, phase_levels=3, horizon=3)
TINY = dict(net_arch=[16, 8])


def small_federation(n: int = 5, seed: int = 0) -> Any:
    """:param n: hotspots. :param seed: the federation's seed."""
    return sagin_envs.make_federation(n, seed=seed, **SMALL)


def small_model(n: int = 5, **kwargs: Any) -> FedPG:
    """FedPG-AP on :func:`small_federation` with tiny batches and network; ``kwargs`` override."""
    defaults = dict(local_batch=4, master_batch=3, policy_kwargs=TINY, seed=0, thresholds=(0.5, 1.0))
    defaults.update(kwargs)
    return FedPG("HybridMlpPolicy", small_federation(n), **defaults)


def reload_and_continue(model: FedPG, traces: int, n: int = 5) -> FedPG:
    """
    Save ``model``, train it ``traces`` more traces, load the save on :func:`small_federation` and
    train that as far; assert both end with the same parameters, bit for bit.

    :return: The loaded model, for checks of its own state.
    """
    buffer = io.BytesIO()
    model.save(buffer)
    buffer.seek(0)
    model.learn(total_traces=traces, reset_num_timesteps=False)
    loaded = FedPG.load(buffer, env=small_federation(n))
    loaded.learn(total_traces=traces, reset_num_timesteps=False)
    for x, y in zip(model.policy.parameters(), loaded.policy.parameters()):
        np.testing.assert_array_equal(x.detach().numpy(), y.detach().numpy())
    return loaded
