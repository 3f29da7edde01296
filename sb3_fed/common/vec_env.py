"""An SB3 ``VecEnv`` over a natively batched Gymnasium ``VectorEnv``.

SB3's ``DummyVecEnv`` steps its copies one by one in Python; ``SAGINVectorEnv`` steps B copies
in one numpy call. :class:`BatchedVecEnv` lets stock SB3 algorithms (PPO, A2C, ... and FedPG's
local learners, ``FedPG(local_learner_n_envs=B)``) drive such an env with SB3's conventions:

- ``step`` returns ``(obs, rewards, dones, infos)`` with ``dones = terminated | truncated``;
- at an episode end, ``infos[i]["terminal_observation"]`` holds the last observation and
  ``infos[i]["TimeLimit.truncated"]`` says whether it was a truncation, and the returned
  observation is already the next episode's first (SB3 resets in the same step);
- ``seed(s)`` seeds the next ``reset``.

The copies must end their episodes together, as ``SAGINVectorEnv``'s do (they share one
horizon and step in lockstep): the next episodes then start with one ``reset()`` of the
whole batch, which draws from the vector env's own generator exactly as Gymnasium's
``NEXT_STEP`` autoreset would. A batch where only some copies end raises ``RuntimeError``.

Wrap it in SB3's ``VecMonitor`` for episode returns (``info["episode"]``), as SB3's
``make_vec_env`` wraps each copy in a ``Monitor``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn


class BatchedVecEnv(VecEnv):
    """
    SB3 ``VecEnv`` view of a Gymnasium ``VectorEnv`` whose copies end their episodes together.

    :param env: The vector env, e.g. ``FlattenHybridVectorAction(SAGINVectorEnv(num_envs=64))``
        (its single spaces become the ``VecEnv``'s spaces).
    """

    def __init__(self, env: gym.vector.VectorEnv):
        if not isinstance(env, gym.vector.VectorEnv):
            raise TypeError(
                f"env must be a gymnasium VectorEnv (e.g. SAGINVectorEnv), got {type(env).__name__}"
            )
        self.env = env
        self._actions: np.ndarray | None = None
        super().__init__(int(env.num_envs), env.single_observation_space, env.single_action_space)

    def reset(self) -> np.ndarray:
        """Start new episodes in every copy (seeded by the last ``seed()``, if any)."""
        seed, options = self._seeds[0], self._options[0] or None
        obs, _ = self.env.reset(seed=seed, options=options)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        obs, rewards, terminated, truncated, _ = self.env.step(self._actions)
        self._actions = None
        dones = np.logical_or(terminated, truncated)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if dones.any():
            if not dones.all():
                raise RuntimeError(
                    f"BatchedVecEnv: copies {np.flatnonzero(dones).tolist()} of {self.num_envs} ended their episode "
                    "alone; the copies of the vector env must end together (use SB3's DummyVecEnv otherwise)"
                )
            time_limit = np.logical_and(truncated, np.logical_not(terminated))
            infos = [
                {"terminal_observation": last, "TimeLimit.truncated": bool(cut)}
                for last, cut in zip(np.array(obs), time_limit)
            ]
            obs, _ = self.env.reset()
        return obs, np.asarray(rewards, dtype=np.float32), dones, infos

    def close(self) -> None:
        self.env.close()

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """The vector env's own frame (``SAGINVectorEnv`` draws copy 0)."""
        return self.env.render()

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [self.env.render()]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The vector env's attribute, once per requested copy (the copies share it)."""
        return [getattr(self.env, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        result = getattr(self.env, method_name)(*method_args, **method_kwargs)
        return [result] * len(self._get_indices(indices))

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False] * len(self._get_indices(indices))


__all__ = ["BatchedVecEnv"]
