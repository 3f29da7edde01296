"""rgb_array frames and episode GIFs (sagin_envs.render)."""

from __future__ import annotations

import itertools
import os

import gymnasium as gym
import numpy as np
import pytest
from PIL import Image

import sagin_envs
from sagin_envs.baselines import AlignedHoverPolicy
from sagin_envs.render import save_gif


def _colours(frame: np.ndarray) -> int:
    return len(np.unique(frame.reshape(-1, 3), axis=0))


@pytest.fixture(scope="module")
def frames() -> list[np.ndarray]:
    env = gym.make("SAGIN-Hotspot-v0", render_mode="rgb_array", horizon=4)
    policy = AlignedHoverPolicy(env)
    obs, info = env.reset(seed=0)
    shown = [env.render()]
    for _ in range(4):
        obs, _, _, _, info = env.step(policy(obs, info))
        shown.append(env.render())
    return shown


def test_frames_are_uint8_rgb_and_not_blank(frames):
    for frame in frames:
        assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
        assert frame.shape[:2] == frames[0].shape[:2] and min(frame.shape[:2]) > 100
        assert _colours(frame) > 20  # map, users, UAV, arrow, bars, text
        assert (frame < 128).any() and (frame > 200).any()


def test_frames_change_between_slots(frames):
    for before, after in itertools.pairwise(frames):
        assert np.mean(np.any(before != after, axis=-1)) > 1e-3  # > 0.1% of the pixels


def test_render_without_a_mode_returns_none():
    env = gym.make("SAGIN-Hotspot-v0")
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


def test_vector_env_renders_copy_zero():
    vec = sagin_envs.SAGINVectorEnv(2, render_mode="rgb_array", horizon=3)
    vec.reset(seed=0)
    frame = vec.render()
    assert frame.dtype == np.uint8 and frame.shape[2] == 3 and _colours(frame) > 20


def test_save_gif_is_atomic_and_readable(tmp_path, frames):
    path = save_gif(frames, tmp_path / "sub" / "episode.gif", fps=5)
    assert path == tmp_path / "sub" / "episode.gif"
    assert os.listdir(path.parent) == ["episode.gif"]  # no temporary file left behind
    with Image.open(path) as gif:
        assert gif.format == "GIF" and gif.n_frames == len(frames)
        assert gif.size == (frames[0].shape[1], frames[0].shape[0])
        assert gif.info["duration"] == 200


def test_save_gif_validation(tmp_path, frames):
    with pytest.raises(ValueError, match="frames"):
        save_gif([], tmp_path / "empty.gif")
    with pytest.raises(ValueError, match="fps"):
        save_gif(frames[:1], tmp_path / "slow.gif", fps=0)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("kwargs", [{"fas_ratio": 0.0}, {"fas_ratio": 1.0}, {"activation_prob": 0.0}])
def test_frames_render_when_a_kind_of_user_is_missing(kwargs):
    """Regression: a slot without any active FAS (or single-antenna) user used to crash the colour scale."""
    env = gym.make("SAGIN-Hotspot-v0", render_mode="rgb_array", n_elements=8, horizon=4, **kwargs)
    env.reset(seed=1)
    frames = [env.render()]
    for _ in range(4):
        env.step(env.action_space.sample())
        frames.append(env.render())
    assert all(frame.dtype == np.uint8 and frame.shape == frames[0].shape for frame in frames)


def test_importing_render_does_not_switch_the_matplotlib_backend():
    import subprocess
    import sys

    code = (
        "import matplotlib; matplotlib.use('svg'); import sagin_envs.render; "
        "import gymnasium as gym; env = gym.make('SAGIN-Hotspot-v0', render_mode='rgb_array'); "
        "env.reset(seed=0); env.render(); print(matplotlib.get_backend())"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "svg"
