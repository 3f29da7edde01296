"""The hybrid action of a UAV-RIS relay (paper Eq. relay_action, constraints C3-C5).

``Dict({"flight": Box(0, 1, (2,)), "ris": MultiDiscrete([C] * M)})``; ris[m] is the phase
index c of element m (phi = 2 pi c / C). The flight's meaning is the config's ``flight``
form (:func:`sagin_envs.geometry.flight_displacement`):

- ``"polar"`` (paper, C3-C4): flight[0] is the yaw as a fraction of a turn, flight[1] the
  flight distance as a fraction of v_max; (any yaw, 0) hovers.
- ``"cartesian"`` (beyond the paper): the displacement is v_max (2 flight - 1) per axis
  (x, y), scaled down to length v_max when longer (C3); (0.5, 0.5) hovers.
- ``"waypoint"`` (beyond the paper): flight names the target point area (2 flight - 1) per
  axis; the UAV flies straight toward it by at most v_max per slot (C3) and stops there.

Malformed actions raise a ``ValueError`` that says what is wrong; nothing is silently
clipped except float rounding at the [0, 1] edges.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from sagin_envs.config import SystemConfig

#: flight values this far outside [0, 1] are float rounding and are clipped; beyond it they are errors
FLIGHT_TOLERANCE = 1e-5


def hybrid_action_space(config: SystemConfig, seed: int | None = None) -> spaces.Dict:
    """The action space of one hotspot."""
    return spaces.Dict(
        {
            "flight": spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32),
            "ris": spaces.MultiDiscrete(np.full(config.n_elements, config.phase_levels, dtype=np.int64)),
        },
        seed=seed,
    )


def validate_action(
    action: Any, config: SystemConfig, num_copies: int | None
) -> tuple[np.ndarray, np.ndarray]:
    """Check an action (or a batch of them) and return it as arrays.

    :param action: a mapping with keys ``"flight"`` and ``"ris"``
    :param config: the system configuration (M, C)
    :param num_copies: B for a batched action, or None for a single one
    :return: flight (B, 2) float64 in [0, 1] and ris (B, M) int64 in [0, C - 1]
    """
    if not hasattr(action, "keys") or set(action.keys()) != {"flight", "ris"}:
        keys = sorted(action.keys()) if hasattr(action, "keys") else type(action).__name__
        raise ValueError(f"action must be a dict with keys ['flight', 'ris'], got {keys}")
    batch = (num_copies,) if num_copies is not None else ()
    try:
        flight = np.asarray(action["flight"])
        real = flight.dtype.kind in "biuf"  # complex, strings, objects: never cast silently
    except ValueError:  # ragged nested sequences
        real = False
    if not real:
        raise ValueError(f"action['flight'] must be an array of real numbers, got {action['flight']!r}")
    flight = flight.astype(np.float64)
    if flight.shape != (*batch, 2):
        raise ValueError(f"action['flight'] must have shape {(*batch, 2)}, got {flight.shape}")
    if not np.all(np.isfinite(flight)):
        raise ValueError(f"action['flight'] must be finite, got {flight}")
    if np.any(flight < -FLIGHT_TOLERANCE) or np.any(flight > 1.0 + FLIGHT_TOLERANCE):
        raise ValueError(
            f"action['flight'] values must lie in [0, 1], got min {flight.min()} max {flight.max()}"
        )
    try:
        ris = np.asarray(action["ris"])
    except ValueError:  # ragged nested sequences
        message = f"action['ris'] must be an array of integer phase indices, got {action['ris']!r}"
        raise ValueError(message) from None
    shape = (*batch, config.n_elements)
    if ris.shape != shape:
        raise ValueError(f"action['ris'] must have shape {shape}, got {ris.shape}")
    if not np.issubdtype(ris.dtype, np.integer):
        if (
            not np.issubdtype(ris.dtype, np.floating)
            or not np.all(np.isfinite(ris))
            or np.any(ris != np.round(ris))
        ):
            raise ValueError(f"action['ris'] must hold integer phase indices, got dtype {ris.dtype}")
    # range check before the cast to int64, which would wrap huge values around
    if np.any(ris < 0) or np.any(ris >= config.phase_levels):
        raise ValueError(
            f"action['ris'] phase indices must lie in [0, {config.phase_levels - 1}], "
            f"got min {ris.min()} max {ris.max()}"
        )
    ris = ris.astype(np.int64)
    flight = np.clip(flight, 0.0, 1.0).reshape(-1, 2)
    return flight, ris.reshape(-1, config.n_elements)


def phases(ris: np.ndarray, phase_levels: int) -> np.ndarray:
    """C5: phi = 2 pi c / C for phase indices c in {0, ..., C - 1} (the paper's c - 1)."""
    return 2.0 * np.pi * ris / phase_levels
