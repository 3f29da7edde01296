"""Tiny environments for fast FedPG tests (no dependency on sagin_envs)."""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class ToyHybridEnv(gym.Env):
    """
    A hybrid-action toy problem with the same action structure as ``SAGIN-Hotspot-v0``.

    Description:
        Every step draws a fresh observation ``o ~ U[-1, 1]^4``. The best flight action is
        ``(o[0:2] + 1) / 2`` and the best level of every RIS element is
        ``floor((o[3] + 1) / 2 * n_levels)`` (clipped to ``n_levels - 1``), so a policy that
        reads the observation can learn both parts. ``o[2]`` is a distractor.

    Action Space:
        ``Dict({"flight": Box(0, 1, (2,), float32), "ris": MultiDiscrete([n_levels] * n_elements)})``.

    Observation Space:
        ``Box(-1, 1, (4,), float32)``.

    Rewards:
        ``1 - mean|flight - target_flight| + mean(ris == target_level)``, in [0, 2].

    Starting State:
        The first observation is drawn from the env's seeded ``np_random``.

    Episode End:
        Truncated after ``horizon`` steps (default 5); never terminated.

    Arguments:
        ``n_elements`` (default 3), ``n_levels`` (default 4), ``horizon`` (default 5).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, n_elements: int = 3, n_levels: int = 4, horizon: int = 5):
        super().__init__()
        self.n_elements = n_elements
        self.n_levels = n_levels
        self.horizon = horizon
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
        self.action_space = spaces.Dict(
            {
                "flight": spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32),
                "ris": spaces.MultiDiscrete([n_levels] * n_elements),
            }
        )
        self._obs = np.zeros(4, dtype=np.float32)
        self._t = 0

    def _draw_obs(self) -> np.ndarray:
        return self.np_random.uniform(-1.0, 1.0, size=4).astype(np.float32)

    def target_flight(self, obs: np.ndarray) -> np.ndarray:
        """:return: The best flight action for ``obs``."""
        return (obs[:2] + 1.0) / 2.0

    def target_level(self, obs: np.ndarray) -> int:
        """:return: The best level (the same for every RIS element) for ``obs``."""
        return int(min(np.floor((obs[3] + 1.0) / 2.0 * self.n_levels), self.n_levels - 1))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._t = 0
        self._obs = self._draw_obs()
        return self._obs.copy(), {}

    def step(self, action: dict[str, np.ndarray]):
        flight = np.asarray(action["flight"], dtype=np.float64)
        ris = np.asarray(action["ris"])
        flight_error = float(np.mean(np.abs(flight - self.target_flight(self._obs))))
        ris_hits = float(np.mean(ris == self.target_level(self._obs)))
        reward = 1.0 - flight_error + ris_hits
        self._t += 1
        self._obs = self._draw_obs()
        truncated = self._t >= self.horizon
        info = {"flight_error": flight_error, "ris_hits": ris_hits}
        return self._obs.copy(), reward, False, truncated, info
