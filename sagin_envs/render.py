"""Pictures of a hotspot: ``rgb_array`` frames and episode GIFs (matplotlib, no screen needed).

A frame is a top view of the hotspot: users (circle = single antenna, diamond = FAS;
filled and coloured by their rate when active, hollow grey when inactive), the UAV's
path so far and its position, an arrow towards the serving satellite's ground track,
and the slot's mean rate. Beside it, a bar of each active user's rate.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from sagin_envs.config import SystemConfig
from sagin_envs.files import atomic_path

FRAME_SIZE_INCHES = (8.0, 4.6)
FRAME_DPI = 80


def render_frame(
    config: SystemConfig,
    users: np.ndarray,
    fas: np.ndarray,
    active: np.ndarray,
    uav_path: np.ndarray,
    satellite: np.ndarray,
    user_rates_bps: np.ndarray | None,
    mean_rate_bps: float | None,
    t: int,
) -> np.ndarray:
    """Draw one slot of one hotspot.

    :param config: system configuration (area, horizon)
    :param users: (K, 3) user positions in metres
    :param fas: (K,) FAS flags
    :param active: (K,) activation of the slot
    :param uav_path: (t + 1, 3) UAV positions from take-off to now
    :param satellite: (3,) serving satellite position in metres
    :param user_rates_bps: (K,) rates of the slot, or None before the first step
    :param mean_rate_bps: mean rate of the active users, or None before the first step
    :param t: slots played so far
    :return: (height, width, 3) uint8 image
    """
    fig = Figure(figsize=FRAME_SIZE_INCHES, dpi=FRAME_DPI)
    canvas = FigureCanvasAgg(fig)
    grid = fig.add_gridspec(1, 2, width_ratios=(1.6, 1.0), wspace=0.3, bottom=0.2, top=0.9)
    ax_map, ax_bar = fig.add_subplot(grid[0]), fig.add_subplot(grid[1])
    _draw_map(ax_map, config, users, fas, active, uav_path, satellite, user_rates_bps)
    _draw_rates(ax_bar, fas, active, user_rates_bps)
    rate = "-" if mean_rate_bps is None else f"{mean_rate_bps / 1e3:,.1f} kbps"
    fig.suptitle(f"slot {t}/{config.horizon}   mean rate of active users: {rate}", fontsize=11)
    canvas.draw()
    # A bare Figure on an Agg canvas: no pyplot, so no global backend switch (Jupyter's inline
    # backend keeps working) and nothing to close.
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def _draw_map(ax, config, users, fas, active, uav_path, satellite, rates) -> None:
    half_x, half_y = config.area
    ax.set_xlim(-half_x * 1.05, half_x * 1.05)
    ax.set_ylim(-half_y * 1.05, half_y * 1.05)
    ax.set_aspect("equal")
    ax.add_patch(Rectangle((-half_x, -half_y), 2 * half_x, 2 * half_y, fill=False, lw=1, color="0.6"))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    # one colour scale for both kinds of user, so their rates compare at a glance
    top = float(rates[active].max()) / 1e3 if rates is not None and active.any() else 1.0
    scale = Normalize(vmin=0.0, vmax=max(top, 1e-12))
    for is_fas, marker in ((False, "o"), (True, "D")):
        idle = (fas == is_fas) & ~active
        ax.scatter(users[idle, 0], users[idle, 1], marker=marker, s=40, facecolors="none", edgecolors="0.6")
        on = (fas == is_fas) & active
        if not on.any():
            continue
        colour = (
            {"c": "tab:blue"} if rates is None else {"c": rates[on] / 1e3, "cmap": "viridis", "norm": scale}
        )
        ax.scatter(
            users[on, 0],
            users[on, 1],
            marker=marker,
            s=55,
            **colour,
            edgecolors="k",
            linewidths=0.5,
            label="FAS user" if is_fas else "single-antenna user",
        )
    ax.plot(uav_path[:, 0], uav_path[:, 1], "-", color="tab:red", lw=1.5, alpha=0.8)
    ax.plot(uav_path[-1, 0], uav_path[-1, 1], marker="^", ms=11, color="tab:red", mec="k", label="UAV-RIS")
    # The satellite is ~550 km up: show the direction of its ground track from the UAV. The
    # arrow starts beside the UAV marker and the label sits beyond its head, so neither
    # hides the UAV.
    direction = satellite[:2] - uav_path[-1, :2]
    norm = np.linalg.norm(direction)
    if norm > 1e-6:
        unit = direction / norm
        tail = uav_path[-1, :2] + unit * 0.05 * half_x
        head = uav_path[-1, :2] + unit * 0.22 * half_x
        ax.annotate(
            "",
            xy=(head[0], head[1]),
            xytext=(tail[0], tail[1]),
            arrowprops={"arrowstyle": "->", "color": "tab:orange", "lw": 1.5},
        )
        label = head + unit * 0.04 * half_x
        ax.text(
            label[0],
            label[1],
            "LEO",
            color="tab:orange",
            fontsize=8,
            ha="left" if unit[0] >= 0 else "right",
            va="bottom" if unit[1] >= 0 else "top",
        )
    # Below the map, so it never covers users near a corner.
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=3, fontsize=7, frameon=False)


def _draw_rates(ax, fas, active, rates) -> None:
    index = np.arange(fas.shape[0])
    values = np.zeros(fas.shape[0]) if rates is None else rates / 1e3
    colours = np.where(fas, "tab:purple", "tab:blue")
    colours = np.where(active, colours, "0.8")
    ax.barh(index, values, color=colours)
    ax.set_yticks(index)
    ax.set_yticklabels([f"{k}{' F' if f else ''}" for k, f in enumerate(fas)], fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("user rate (kbps)")
    ax.set_title("purple: FAS, grey: inactive", fontsize=8)


def save_gif(frames: Sequence[np.ndarray], path: str | os.PathLike, fps: float = 4.0) -> Path:
    """Write frames as an animated GIF, atomically (temp file, then rename).

    :param frames: rgb uint8 images of equal size
    :param path: destination ``.gif``
    :param fps: frames per second
    :return: the path written
    """
    from PIL import Image

    if len(frames) == 0:
        raise ValueError("frames must hold at least one image, got none")
    if fps <= 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    images = [Image.fromarray(np.asarray(frame, dtype=np.uint8)) for frame in frames]
    with atomic_path(path) as tmp:
        images[0].save(
            tmp,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            duration=int(1000 / fps),
            loop=0,
            optimize=True,
        )
    return Path(path)
