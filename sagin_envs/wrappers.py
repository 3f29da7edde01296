"""Hybrid-action wrappers that let stock SB3 algorithms drive ``SAGIN-Hotspot-v0``.

The env's action is the paper's hybrid relay action (Eq. relay_action, C3-C5)::

    Dict({"flight": Box(0, 1, (2,), float32), "ris": MultiDiscrete([C] * M)})

Stock SB3 algorithms (PPO, A2C, ...) take a single ``Box``, ``Discrete`` or
``MultiDiscrete`` action, never a ``Dict``. Two wrappers close the gap:

* :class:`FlattenHybridAction` -> ``Box(0, 1, (2 + M,), float32)``: flight values as they
  are, then M phase values in [0, 1] quantised to the C phase levels
  (``c = round(v (C - 1))``, level grid ``v = c / (C - 1)``).
  :class:`FlattenHybridVectorAction` does the same for a batched
  :class:`sagin_envs.vector.SAGINVectorEnv` (actions of shape (B, 2 + M)).
* :class:`DiscretizeHybridAction` -> ``MultiDiscrete([n_headings, n_speeds] + [C] * M)``:
  the flight move on a heading x speed grid (told to the env in its ``flight`` form, polar,
  cartesian or waypoint), the phase indices passed through.

Both raise ``ValueError`` on malformed actions (wrong shape, NaN, values outside the
space) instead of clipping them; only float rounding within ``ACTION_TOLERANCE`` of the
[0, 1] edges is clipped. The conversion helpers (:func:`phase_index`,
:func:`phase_value`, :func:`bins_to_flight`, :func:`flight_to_bins`) are vectorised
over any leading batch shape, so they also serve the batched
:class:`sagin_envs.vector.SAGINVectorEnv`.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from sagin_envs.geometry import flight_action, flight_displacement

__all__ = [
    "ACTION_DYNAMICS_KINDS",
    "ACTION_TOLERANCE",
    "DiscretizeHybridAction",
    "FlattenHybridAction",
    "FlattenHybridVectorAction",
    "action_dynamics",
    "bins_to_flight",
    "flight_to_bins",
    "phase_index",
    "phase_value",
]

#: values at most this far outside [0, 1] are float rounding and are clipped; beyond it they are errors
ACTION_TOLERANCE = 1e-6

#: the kinds an env may declare for an action component in ``action_dynamics``
ACTION_DYNAMICS_KINDS = ("dynamic", "immediate")


# ---------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------
def _as_float_array(name: str, values: Any) -> np.ndarray:
    try:
        array = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array, got {type(values).__name__}") from None
    return array


def _check_unit_interval(name: str, values: np.ndarray, tolerance: float = ACTION_TOLERANCE) -> np.ndarray:
    """Raise unless every value is finite and in [0, 1] (up to ``tolerance``); return them clipped."""
    if not np.all(np.isfinite(values)):
        bad = np.flatnonzero(~np.isfinite(values))[:5].tolist()
        raise ValueError(f"{name} must be finite, got NaN or inf at (flat) index {bad}")
    if values.size and (values.min() < -tolerance or values.max() > 1.0 + tolerance):
        raise ValueError(
            f"{name} must lie in [0, 1] (tolerance {tolerance:g}), "
            f"got min {values.min():.6g} max {values.max():.6g}"
        )
    return np.clip(values, 0.0, 1.0)


def _as_index_array(name: str, values: Any, upper: Any) -> np.ndarray:
    """Integer indices in [0, upper) (``upper`` broadcasts against ``values``), as int64."""
    array = np.asarray(values)
    if array.dtype == np.bool_ or not np.issubdtype(array.dtype, np.number):
        raise ValueError(f"{name} must hold integer indices, got dtype {array.dtype}")
    if not np.issubdtype(array.dtype, np.integer):
        if not np.all(np.isfinite(array)) or np.any(array != np.round(array)):
            raise ValueError(f"{name} must hold integer indices, got non-integer values ({array.dtype})")
    array = array.astype(np.int64)
    upper = np.broadcast_to(np.asarray(upper, dtype=np.int64), array.shape)
    bad = (array < 0) | (array >= upper)
    if np.any(bad):
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        where = f" at index {list(first)}" if first else ""
        raise ValueError(
            f"{name} indices must lie in [0, n - 1]; got {array[first]}{where}, "
            f"where n = {upper[first]} ({int(bad.sum())} value(s) out of range)"
        )
    return array


def _check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _hybrid_sizes(env: gym.Env | gym.vector.VectorEnv) -> tuple[int, int]:
    """(M, C) of a hybrid SAGIN action space (a vector env's single one); ``ValueError`` if not one."""
    space = env.single_action_space if isinstance(env, gym.vector.VectorEnv) else env.action_space
    expected = "Dict({'flight': Box(0, 1, (2,)), 'ris': MultiDiscrete([C] * M)})"
    if not isinstance(space, spaces.Dict) or set(space.spaces) != {"flight", "ris"}:
        raise ValueError(f"env.action_space must be the hybrid action {expected}, got {space}")
    flight, ris = space["flight"], space["ris"]
    if (
        not isinstance(flight, spaces.Box)
        or flight.shape != (2,)
        or not np.all(flight.low == 0.0)
        or not np.all(flight.high == 1.0)
    ):
        raise ValueError(f"env.action_space['flight'] must be Box(0, 1, (2,)), got {flight}")
    if not isinstance(ris, spaces.MultiDiscrete) or ris.nvec.ndim != 1 or ris.nvec.size == 0:
        raise ValueError(f"env.action_space['ris'] must be MultiDiscrete([C] * M), got {ris}")
    if np.any(ris.nvec != ris.nvec[0]) or np.any(ris.start != 0) or ris.nvec[0] < 2:
        raise ValueError(f"env.action_space['ris'] must give every element the same C >= 2 levels, got {ris}")
    return int(ris.nvec.size), int(ris.nvec[0])


# ---------------------------------------------------------------------------
# Batched conversion helpers
# ---------------------------------------------------------------------------
def phase_index(values: Any, phase_levels: int) -> np.ndarray:
    """Quantise phase values in [0, 1] to phase indices: ``c = round(v (C - 1))``.

    Ties (``v (C - 1)`` exactly halfway between two levels) round up. Works on any shape.

    :param values: phase values in [0, 1] (NaN or values outside raise ``ValueError``)
    :param phase_levels: number of phase levels C (>= 2)
    :return: int64 phase indices in {0, ..., C - 1}, same shape as ``values``
    """
    levels = _check_int("phase_levels", phase_levels, 2)
    values = _check_unit_interval("phase values", _as_float_array("phase values", values))
    return np.floor(values * (levels - 1) + 0.5).astype(np.int64)


def phase_value(indices: Any, phase_levels: int) -> np.ndarray:
    """The level grid: phase index c -> value ``c / (C - 1)`` in [0, 1]. Works on any shape.

    ``phase_index(phase_value(c, C), C) == c`` for every c, and
    ``phase_value(phase_index(v, C), C) == v`` for every v on the grid (float32, exact).

    :param indices: integer phase indices in {0, ..., C - 1}
    :param phase_levels: number of phase levels C (>= 2)
    :return: float32 values, same shape as ``indices``
    """
    levels = _check_int("phase_levels", phase_levels, 2)
    indices = _as_index_array("phase indices", indices, levels)
    return (indices / (levels - 1)).astype(np.float32)


def bins_to_flight(bins: Any, n_headings: int, n_speeds: int) -> np.ndarray:
    """Flight bins (heading k, speed s) -> flight action ``(k / n_headings, s / (n_speeds - 1))``.

    Heading k is the yaw ``2 pi k / n_headings`` (evenly spaced, 0 included, 2 pi excluded);
    speed s is the distance ``v_max s / (n_speeds - 1)`` (0 = hover, n_speeds - 1 = v_max).

    :param bins: integer array of shape (..., 2): heading in [0, n_headings), speed in [0, n_speeds)
    :param n_headings: number of heading bins (>= 1)
    :param n_speeds: number of speed bins (>= 2)
    :return: float32 flight actions of shape (..., 2) in [0, 1]
    """
    n_headings = _check_int("n_headings", n_headings, 1)
    n_speeds = _check_int("n_speeds", n_speeds, 2)
    bins = np.asarray(bins)
    if bins.ndim == 0 or bins.shape[-1] != 2:
        raise ValueError(f"flight bins must have shape (..., 2), got {bins.shape}")
    bins = _as_index_array("flight bins", bins, np.array([n_headings, n_speeds]))
    return (bins / np.array([n_headings, n_speeds - 1], dtype=np.float64)).astype(np.float32)


def _check_flight(flight: Any) -> np.ndarray:
    """Flight actions (..., 2) in [0, 1] as float64 (float rounding at the edges clipped)."""
    flight = _as_float_array("flight", flight)
    if flight.ndim == 0 or flight.shape[-1] != 2:
        raise ValueError(f"flight must have shape (..., 2), got {flight.shape}")
    return _check_unit_interval("flight", flight)


def flight_to_bins(flight: Any, n_headings: int, n_speeds: int) -> np.ndarray:
    """The nearest flight bins of a flight action (inverse of :func:`bins_to_flight` on the grid).

    The yaw is circular: heading ``round(flight[0] n_headings) mod n_headings``, so
    ``flight[0] = 1`` (a full turn) maps to heading 0. Speed ``round(flight[1] (n_speeds - 1))``.
    Ties round up.

    :param flight: flight actions of shape (..., 2) in [0, 1]
    :param n_headings: number of heading bins (>= 1)
    :param n_speeds: number of speed bins (>= 2)
    :return: int64 bins of shape (..., 2)
    """
    n_headings = _check_int("n_headings", n_headings, 1)
    n_speeds = _check_int("n_speeds", n_speeds, 2)
    flight = _check_flight(flight)
    scale = np.array([n_headings, n_speeds - 1], dtype=np.float64)
    bins = np.floor(flight * scale + 0.5).astype(np.int64)
    bins[..., 0] %= n_headings
    return bins


def _check_hybrid(action: Any, n_elements: int, phase_levels: int) -> tuple[np.ndarray, np.ndarray]:
    """A single hybrid Dict action as (flight float64 (2,) in [0, 1], ris int64 (M,))."""
    if not hasattr(action, "keys") or set(action.keys()) != {"flight", "ris"}:
        keys = sorted(action.keys()) if hasattr(action, "keys") else type(action).__name__
        raise ValueError(f"action must be a dict with keys ['flight', 'ris'], got {keys}")
    flight = _as_float_array("action['flight']", action["flight"])
    if flight.shape != (2,):
        raise ValueError(f"action['flight'] must have shape (2,), got {flight.shape}")
    flight = _check_unit_interval("action['flight']", flight)
    ris = np.asarray(action["ris"])
    if ris.shape != (n_elements,):
        raise ValueError(f"action['ris'] must have shape ({n_elements},), got {ris.shape}")
    return flight, _as_index_array("action['ris']", ris, phase_levels)


# ---------------------------------------------------------------------------
# Wrappers
# ---------------------------------------------------------------------------
class FlattenHybridAction(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """
    ## Description
    Flattens the hybrid SAGIN action into one ``Box`` so that stock SB3 algorithms with a
    Gaussian policy (PPO, A2C, SAC, TD3, ...) can drive the env. The M phase indices
    become M continuous values in [0, 1], quantised to the C levels on the way in.

    ## Action Space
    ``Box(0, 1, (2 + M,), float32)``:

    * ``a[0:2]`` -> ``flight`` unchanged, in the env's ``flight`` form (polar: yaw and
      distance fractions, C3-C4; cartesian: per-axis displacement fractions; waypoint: the
      target point's per-axis fractions of the area);
    * ``a[2 + m]`` = v -> phase index ``c = round(v (C - 1))`` of element m (ties up),
      i.e. the level grid is ``v = c / (C - 1)`` and Box value -> index -> Box is exact on
      the grid (C5: phi = 2 pi c / C).

    Values outside [0, 1] (beyond a float-rounding tolerance of ``ACTION_TOLERANCE``),
    NaN or a wrong shape raise ``ValueError``; nothing else is clipped. SB3's PPO and A2C
    clip their Gaussian samples to the Box bounds before stepping, so they always pass
    valid actions.

    ## Observation Space, Rewards, Episode End
    Those of the wrapped env, unchanged.

    ## Example
    ```python
    import gymnasium as gym
    import sagin_envs
    from sagin_envs.wrappers import FlattenHybridAction
    from stable_baselines3 import PPO

    env = FlattenHybridAction(gym.make("SAGIN-Hotspot-v0", n_elements=16, phase_levels=8))
    env.action_space  # Box(0.0, 1.0, (18,), float32)
    model = PPO("MlpPolicy", env, seed=0).learn(20_000)
    ```

    :param env: an env with the hybrid action ``Dict({"flight": Box(0, 1, (2,)), "ris":
        MultiDiscrete([C] * M)})``, e.g. ``gym.make("SAGIN-Hotspot-v0")``
    """

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ActionWrapper.__init__(self, env)
        self.n_elements, self.phase_levels = _hybrid_sizes(env)
        self.action_space = spaces.Box(0.0, 1.0, shape=(2 + self.n_elements,), dtype=np.float32)

    def phase_index(self, values: Any) -> np.ndarray:
        """Phase values in [0, 1] (any shape) -> int64 phase indices, see :func:`phase_index`."""
        return phase_index(values, self.phase_levels)

    def phase_value(self, indices: Any) -> np.ndarray:
        """Phase indices (any shape) -> float32 values on the level grid, see :func:`phase_value`."""
        return phase_value(indices, self.phase_levels)

    def action(self, action: Any) -> dict[str, np.ndarray]:
        """Box action (2 + M,) -> hybrid Dict action of the wrapped env.

        :param action: array of shape (2 + M,) in [0, 1]
        :return: ``{"flight": float32 (2,), "ris": int64 (M,)}``
        """
        values = _as_float_array("action", action)
        if values.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {values.shape}")
        values = _check_unit_interval("action", values)
        return {"flight": values[:2].astype(np.float32), "ris": self.phase_index(values[2:])}

    def reverse_action(self, action: Any) -> np.ndarray:
        """Hybrid Dict action -> Box action (2 + M,); ``action(reverse_action(a))`` returns ``a``.

        :param action: ``{"flight": (2,) in [0, 1], "ris": (M,) integers in [0, C - 1]}``
        :return: float32 array of shape (2 + M,)
        """
        flight, ris = _check_hybrid(action, self.n_elements, self.phase_levels)
        return np.concatenate([flight.astype(np.float32), self.phase_value(ris)])


class FlattenHybridVectorAction(gym.vector.VectorActionWrapper):
    """
    :class:`FlattenHybridAction` for a batched env: ``Box(0, 1, (B, 2 + M), float32)`` actions
    of B copies -> the hybrid batch ``{"flight": (B, 2), "ris": (B, M)}``, in one numpy call.

    Same quantisation (``c = round(v (C - 1))``) and the same ``ValueError`` on malformed
    actions as the single-env wrapper, so a copy of the batch steps exactly as the single env
    wrapped in :class:`FlattenHybridAction` would.

    ```python
    from sagin_envs import SAGINVectorEnv
    from sagin_envs.wrappers import FlattenHybridVectorAction

    envs = FlattenHybridVectorAction(SAGINVectorEnv(num_envs=64))
    envs.single_action_space  # Box(0.0, 1.0, (2 + M,), float32)
    ```

    :param env: a vector env whose single action is the hybrid SAGIN action, e.g.
        :class:`sagin_envs.vector.SAGINVectorEnv`
    """

    def __init__(self, env: gym.vector.VectorEnv) -> None:
        super().__init__(env)
        self.n_elements, self.phase_levels = _hybrid_sizes(env)
        self.single_action_space = spaces.Box(0.0, 1.0, shape=(2 + self.n_elements,), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def actions(self, actions: Any) -> dict[str, np.ndarray]:
        """Box actions (B, 2 + M) -> the hybrid batch of the wrapped env.

        :param actions: array of shape (B, 2 + M) in [0, 1]
        :return: ``{"flight": float32 (B, 2), "ris": int64 (B, M)}``
        """
        values = _as_float_array("actions", actions)
        if values.shape != self.action_space.shape:
            raise ValueError(f"actions must have shape {self.action_space.shape}, got {values.shape}")
        values = _check_unit_interval("actions", values)
        return {
            "flight": values[:, :2].astype(np.float32),
            "ris": phase_index(values[:, 2:], self.phase_levels),
        }


class DiscretizeHybridAction(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """
    ## Description
    Puts the flight action of the hybrid SAGIN action on a heading x speed grid so that the
    whole action is one ``MultiDiscrete``, for stock SB3 algorithms with categorical
    policies (PPO, A2C, ...). The RIS phase indices pass through unchanged.

    ## Action Space
    ``MultiDiscrete([n_headings, n_speeds] + [C] * M)``:

    * ``a[0]`` = k -> ``flight[0] = k / n_headings``: yaw ``2 pi k / n_headings``, evenly
      spaced headings starting at 0 (C4);
    * ``a[1]`` = s -> ``flight[1] = s / (n_speeds - 1)``: distance ``v_max s / (n_speeds - 1)``,
      from hovering (s = 0) to full speed (s = n_speeds - 1) (C3);
    * ``a[2 + m]`` -> ``ris[m]``, the phase index of element m (C5).

    The grid is polar in every flight form. On an env made with ``flight="cartesian"``
    (``env.unwrapped.config.flight``) the wrapper encodes the grid move (heading, distance)
    as that env's cartesian flight action (:func:`sagin_envs.geometry.flight_action`), so a
    bin moves the UAV as it does on a polar env (up to the float32 rounding of the action),
    and :meth:`reverse_action` decodes a cartesian flight back to the nearest bins. On
    ``flight="waypoint"`` it encodes the move as the target point from the UAV's position at
    the time of the call (``env.unwrapped.simulator.uav``), so the same bin makes the same
    move. The helpers :func:`bins_to_flight` and :func:`flight_to_bins` are the polar form.

    Wrong shapes, non-integer values or indices out of range raise ``ValueError``.

    ## Observation Space, Rewards, Episode End
    Those of the wrapped env, unchanged.

    ## Example
    ```python
    import gymnasium as gym
    import sagin_envs
    from sagin_envs.wrappers import DiscretizeHybridAction
    from stable_baselines3 import A2C

    env = DiscretizeHybridAction(gym.make("SAGIN-Hotspot-v0"), n_headings=8, n_speeds=3)
    env.action_space  # MultiDiscrete([8 3 50 50 ... 50])
    model = A2C("MlpPolicy", env, seed=0).learn(10_000)
    ```

    :param env: an env with the hybrid action ``Dict({"flight": Box(0, 1, (2,)), "ris":
        MultiDiscrete([C] * M)})``, e.g. ``gym.make("SAGIN-Hotspot-v0")``
    :param n_headings: number of heading bins (>= 1; 1 means always fly along +x)
    :param n_speeds: number of speed bins (>= 2: hover and full speed at least)
    """

    def __init__(self, env: gym.Env, n_headings: int = 8, n_speeds: int = 3) -> None:
        self.n_headings = _check_int("n_headings", n_headings, 1)
        self.n_speeds = _check_int("n_speeds", n_speeds, 2)
        gym.utils.RecordConstructorArgs.__init__(self, n_headings=self.n_headings, n_speeds=self.n_speeds)
        gym.ActionWrapper.__init__(self, env)
        self.n_elements, self.phase_levels = _hybrid_sizes(env)
        self.action_space = spaces.MultiDiscrete(
            np.array([self.n_headings, self.n_speeds] + [self.phase_levels] * self.n_elements, dtype=np.int64)
        )
        config = getattr(env.unwrapped, "config", None)
        #: the wrapped env's flight form; the grid is polar, so other forms are converted
        self.flight_form = getattr(config, "flight", "polar")
        self._config = config
        self._polar = config.replace(flight="polar") if self.flight_form != "polar" else None

    def bins_to_flight(self, bins: Any) -> np.ndarray:
        """Flight bins (..., 2) -> float32 flight actions (..., 2) of the env's form.

        Polar: :func:`bins_to_flight`; cartesian and waypoint: the same move encoded by
        :func:`sagin_envs.geometry.flight_action` (waypoint: from the UAV's current position).
        """
        flight = bins_to_flight(bins, self.n_headings, self.n_speeds)
        if self.flight_form == "polar":
            return flight
        moves = flight_displacement(flight.reshape(-1, 2), self._polar)
        encoded = flight_action(moves, self._config, self._uav_position())
        return encoded.reshape(flight.shape).astype(np.float32)

    def flight_to_bins(self, flight: Any) -> np.ndarray:
        """Flight actions (..., 2) of the env's form -> nearest int64 bins (..., 2).

        Polar: :func:`flight_to_bins`; cartesian and waypoint: the move decoded by
        :func:`sagin_envs.geometry.flight_displacement` (waypoint: from the UAV's current
        position), then its nearest bins.
        """
        if self.flight_form != "polar":
            values = _check_flight(flight)
            moves = flight_displacement(values.reshape(-1, 2), self._config, self._uav_position())
            flight = flight_action(moves, self._polar).reshape(values.shape)
        return flight_to_bins(flight, self.n_headings, self.n_speeds)

    def _uav_position(self) -> np.ndarray | None:
        """The wrapped env's UAV position (1, 3) for ``flight="waypoint"``, else None."""
        if self.flight_form != "waypoint":
            return None
        return np.asarray(self.env.unwrapped.simulator.uav, dtype=np.float64).reshape(-1, 3)

    def action(self, action: Any) -> dict[str, np.ndarray]:
        """MultiDiscrete action (2 + M,) -> hybrid Dict action of the wrapped env.

        :param action: integers ``[heading, speed, c_0, ..., c_{M-1}]``
        :return: ``{"flight": float32 (2,), "ris": int64 (M,)}``
        """
        array = np.asarray(action)
        if array.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {array.shape}")
        indices = _as_index_array("action", array, self.action_space.nvec)
        return {"flight": self.bins_to_flight(indices[:2]), "ris": indices[2:]}

    def reverse_action(self, action: Any) -> np.ndarray:
        """Hybrid Dict action -> MultiDiscrete action with the nearest flight bins.

        Exact (``action(reverse_action(a)) == a``) when ``a["flight"]`` lies on the grid.

        :param action: ``{"flight": (2,) in [0, 1], "ris": (M,) integers in [0, C - 1]}``
        :return: int64 array of shape (2 + M,)
        """
        flight, ris = _check_hybrid(action, self.n_elements, self.phase_levels)
        return np.concatenate([self.flight_to_bins(flight), ris])


# ---------------------------------------------------------------------------
# Declared action dynamics
# ---------------------------------------------------------------------------
def action_dynamics(env: Any) -> dict[str, str] | None:
    """The env's declaration of which action components change the next state, found through wrappers.

    An env declares it with a class (or instance) attribute ``action_dynamics``, a dict from
    the keys of its ``Dict`` action space to ``"dynamic"`` (the component may change the
    next state) or ``"immediate"`` (it acts on the current step's reward only, and the
    next state's distribution does not depend on it). ``SAGIN-Hotspot-v0`` declares
    ``{"flight": "dynamic", "ris": "immediate"}``. The declaration is about the env's
    dynamics, so it is found below action wrappers such as :class:`FlattenHybridAction`
    too, even though those change how the components are laid out.

    :param env: a ``gymnasium.Env`` (wrapped or not, e.g. from ``gym.make``), a
        ``gymnasium.vector.VectorEnv`` (natively batched, a ``SyncVectorEnv`` or
        ``AsyncVectorEnv``, wrapped or not) or a Stable-Baselines3 ``VecEnv``
    :return: a copy of the declaration, or None if the env declares nothing
    :raises ValueError: if the declaration is not a dict of component names to one of
        ``ACTION_DYNAMICS_KINDS``, or the copies of a vector env disagree
    """
    declaration = _find_action_dynamics(env)
    if declaration is None:
        return None
    if not isinstance(declaration, dict) or not declaration:
        raise ValueError(
            f"action_dynamics must be a non-empty dict of action components to {ACTION_DYNAMICS_KINDS}, "
            f"got {declaration!r}"
        )
    for component, kind in declaration.items():
        if kind not in ACTION_DYNAMICS_KINDS:
            raise ValueError(
                f"action_dynamics[{component!r}] must be one of {ACTION_DYNAMICS_KINDS}, got {kind!r}"
            )
    return dict(declaration)


def _find_action_dynamics(env: Any) -> Any:
    # gymnasium.Env and its wrappers: get_wrapper_attr walks down to the base env.
    if isinstance(env, gym.Env):
        try:
            return env.get_wrapper_attr("action_dynamics")
        except AttributeError:
            return None
    # A natively batched VectorEnv (or a VectorWrapper around one) carries it itself.
    base = getattr(env, "unwrapped", env)
    declared = getattr(base, "action_dynamics", None)
    if declared is not None:
        return declared
    # SyncVectorEnv / AsyncVectorEnv of single envs, or an SB3 VecEnv: ask the copies.
    get_attr = getattr(base, "get_attr", None)
    if get_attr is None:
        return None
    try:
        values = list(get_attr("action_dynamics"))
    except AttributeError:
        return None
    if not values:
        return None
    if any(value != values[0] for value in values[1:]):
        raise ValueError(f"the copies of {type(base).__name__} declare different action_dynamics: {values}")
    return values[0]
