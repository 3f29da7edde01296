"""Shared fixtures for the FedPG tests."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from gymnasium import spaces
from toy_envs import ToyHybridEnv

# Paper Sec. V.A sizes: K = 10 users -> observation 6 + 5K = 56, M = 120 elements, C = 50 levels.
N_ELEMENTS = 120
N_LEVELS = 50
OBS_DIM = 56


@pytest.fixture
def hybrid_action_space() -> spaces.Dict:
    """The hybrid action space of SAGIN-Hotspot-v0 at paper size (M = 120, C = 50)."""
    return spaces.Dict(
        {
            "flight": spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32),
            "ris": spaces.MultiDiscrete([N_LEVELS] * N_ELEMENTS),
        }
    )


@pytest.fixture
def hotspot_observation_space() -> spaces.Box:
    """The observation space of SAGIN-Hotspot-v0 at paper size (56 floats)."""
    return spaces.Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float32)


@pytest.fixture
def toy_env() -> ToyHybridEnv:
    """A small ToyHybridEnv (3 elements, 4 levels, 5 steps), already reset with seed 0."""
    env = ToyHybridEnv()
    env.reset(seed=0)
    return env


@pytest.fixture
def make_toy_env() -> Callable[..., ToyHybridEnv]:
    """Factory of ToyHybridEnv, e.g. one per federated node: ``make_toy_env(n_elements=5)``."""
    return ToyHybridEnv
