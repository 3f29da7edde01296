"""The hybrid-action wrappers: spaces, exact round trips, documented bins, errors."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import sagin_envs  # noqa: F401  (registers SAGIN-Hotspot-v0)
from sagin_envs import SAGINVectorEnv
from sagin_envs.wrappers import (
    ACTION_TOLERANCE,
    DiscretizeHybridAction,
    FlattenHybridAction,
    FlattenHybridVectorAction,
    bins_to_flight,
    flight_to_bins,
    phase_index,
    phase_value,
)

SMALL = {"n_elements": 4, "phase_levels": 8, "n_users": 3}
WRAPPERS = [FlattenHybridAction, DiscretizeHybridAction]


def make(wrapper, wrapper_kwargs=None, **env_kwargs):
    return wrapper(gym.make("SAGIN-Hotspot-v0", **env_kwargs), **(wrapper_kwargs or {}))


# ---------------------------------------------------------------------------
# Spaces and the env checkers
# ---------------------------------------------------------------------------
def test_spaces_at_paper_size():
    flat = make(FlattenHybridAction)
    assert flat.action_space == gym.spaces.Box(0.0, 1.0, shape=(122,), dtype=np.float32)
    assert (flat.n_elements, flat.phase_levels) == (120, 50)
    disc = make(DiscretizeHybridAction)
    assert disc.action_space == gym.spaces.MultiDiscrete([8, 3] + [50] * 120)
    disc45 = make(DiscretizeHybridAction, {"n_headings": 4, "n_speeds": 5})
    assert disc45.action_space.nvec[:3].tolist() == [4, 5, 50]
    # observations and rewards are the wrapped env's
    assert flat.observation_space == flat.env.observation_space
    assert flat.observation_space.shape == (56,)


@pytest.mark.parametrize("wrapper", WRAPPERS)
@pytest.mark.parametrize("kwargs", [{}, SMALL, {"n_elements": 1, "phase_levels": 2, "n_users": 1}])
def test_sb3_check_env(wrapper, kwargs):
    env = make(wrapper, **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env, warn=True)
    messages = [str(w.message) for w in caught]
    # The only advice SB3 gives is the one the spec chose against: a [0, 1] Box instead of [-1, 1].
    unexpected = [m for m in messages if "symmetric and normalized Box" not in m]
    assert unexpected == []
    assert (wrapper is FlattenHybridAction) == bool(messages)


@pytest.mark.parametrize("wrapper", WRAPPERS)
@pytest.mark.parametrize("kwargs", [{}, SMALL])
def test_gymnasium_check_env(wrapper, kwargs):
    env = make(wrapper, **kwargs)
    with warnings.catch_warnings():
        # gymnasium notes that the checked env is a wrapper, which is the point here
        warnings.filterwarnings("ignore", message=".*is different from the unwrapped version.*")
        gym_check_env(env, skip_render_check=True)
    # the wrapper is recorded in the spec, so gymnasium can rebuild it
    assert env.spec.additional_wrappers[-1].name == wrapper.__name__


def test_episode_through_wrapper_is_the_env_episode():
    """Same seed, same Dict actions: the wrapped and the plain env give identical rewards."""
    plain = gym.make("SAGIN-Hotspot-v0", **SMALL)
    flat = make(FlattenHybridAction, **SMALL)
    plain.action_space.seed(3)
    plain.reset(seed=7)
    flat.reset(seed=7)
    for t in range(30):
        dict_action = plain.action_space.sample()
        _, r_plain, term_p, trunc_p, info_p = plain.step(dict_action)
        _, r_flat, term_f, trunc_f, info_f = flat.step(flat.reverse_action(dict_action))
        assert r_flat == r_plain
        assert (term_f, trunc_f) == (term_p, trunc_p) == (False, t == 29)
        np.testing.assert_array_equal(info_f["uav_position"], info_p["uav_position"])


# ---------------------------------------------------------------------------
# FlattenHybridAction: quantisation and round trips
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("levels", [2, 3, 8, 50, 256])
def test_phase_grid_round_trip_is_exact(levels):
    c = np.arange(levels)
    grid = phase_value(c, levels)
    assert grid.dtype == np.float32
    np.testing.assert_array_equal(grid, (c / (levels - 1)).astype(np.float32))
    assert grid[0] == 0.0 and grid[-1] == 1.0
    np.testing.assert_array_equal(phase_index(grid, levels), c)  # Box -> index
    np.testing.assert_array_equal(phase_value(phase_index(grid, levels), levels), grid)  # -> Box, exact


def test_phase_index_rounds_to_nearest_level():
    # C = 5: grid 0, 0.25, 0.5, 0.75, 1; ties (0.125, 0.375, ...) round up
    values = np.array([0.0, 0.1, 0.124, 0.125, 0.374, 0.375, 0.6, 0.874, 0.875, 1.0])
    np.testing.assert_array_equal(phase_index(values, 5), [0, 0, 0, 1, 1, 2, 2, 3, 4, 4])
    rng = np.random.default_rng(0)
    v = rng.random(10_000)
    error = np.abs(phase_value(phase_index(v, 50), 50) - v)
    assert error.max() <= 0.5 / 49 + 1e-7


def test_helpers_are_batched():
    rng = np.random.default_rng(1)
    values = rng.random((4, 6, 16)).astype(np.float32)
    idx = phase_index(values, 8)
    assert idx.shape == (4, 6, 16) and idx.dtype == np.int64
    np.testing.assert_array_equal(idx.reshape(-1), phase_index(values.reshape(-1), 8))
    assert phase_value(idx, 8).shape == (4, 6, 16)
    bins = np.stack([rng.integers(0, 8, (5, 7)), rng.integers(0, 3, (5, 7))], axis=-1)
    flight = bins_to_flight(bins, 8, 3)
    assert flight.shape == (5, 7, 2) and flight.dtype == np.float32
    np.testing.assert_array_equal(flight_to_bins(flight, 8, 3), bins)


@pytest.mark.parametrize("levels", [2, 8, 50])
def test_flatten_box_to_dict_to_box_exact_on_grid(levels):
    env = make(FlattenHybridAction, n_elements=levels, phase_levels=levels, n_users=2)
    grid = phase_value(np.arange(levels), levels)
    box = np.concatenate([np.array([0.3, 0.8], dtype=np.float32), grid[::-1]])  # every level once
    dict_action = env.action(box)
    assert dict_action["flight"].dtype == np.float32 and dict_action["ris"].dtype == np.int64
    np.testing.assert_array_equal(dict_action["ris"], np.arange(levels)[::-1])
    assert env.env.action_space.contains(dict_action)
    np.testing.assert_array_equal(env.reverse_action(dict_action), box)


@pytest.mark.parametrize("kwargs", [{}, SMALL])
def test_flatten_dict_to_box_to_dict_identity(kwargs):
    env = make(FlattenHybridAction, **kwargs)
    env.env.action_space.seed(0)
    for _ in range(200):
        dict_action = env.env.action_space.sample()
        box = env.reverse_action(dict_action)
        assert env.action_space.contains(box)
        back = env.action(box)
        np.testing.assert_array_equal(back["flight"], dict_action["flight"])
        np.testing.assert_array_equal(back["ris"], dict_action["ris"])


def test_flatten_tolerates_float_rounding_only():
    env = make(FlattenHybridAction, **SMALL)
    box = np.array([-5e-7, 1 + 5e-7, -5e-7, 1 + 5e-7, 0.5, 0.5])
    out = env.action(box)
    np.testing.assert_array_equal(out["flight"], [0.0, 1.0])
    np.testing.assert_array_equal(out["ris"], [0, 7, 4, 4])  # 0.5 * 7 = 3.5 -> 4 (ties up)
    for bad in (-2 * ACTION_TOLERANCE, 1 + 2 * ACTION_TOLERANCE):
        with pytest.raises(ValueError, match=r"\[0, 1\]"):
            env.action(np.full(6, bad))


@pytest.mark.parametrize(
    ("box", "match"),
    [
        (np.array([0.5, np.nan, 0.1, 0.2, 0.3, 0.4]), "finite"),
        (np.array([0.5, 0.5, np.inf, 0.2, 0.3, 0.4]), "finite"),
        (np.array([0.5, 0.5, 0.1, 0.2, 0.3, 1.5]), r"must lie in \[0, 1\].*max 1.5"),
        (np.array([-0.1, 0.5, 0.1, 0.2, 0.3, 0.4]), r"must lie in \[0, 1\].*min -0.1"),
        (np.zeros(5), r"shape \(6,\), got \(5,\)"),
        (np.zeros((1, 6)), r"shape \(6,\), got \(1, 6\)"),
        ("0.5", "shape"),
        (["a"] * 6, "numeric"),
    ],
)
def test_flatten_bad_actions_raise(box, match):
    env = make(FlattenHybridAction, **SMALL)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.action(box)
    with pytest.raises(ValueError, match=match):
        env.step(box)


@pytest.mark.parametrize(
    ("action", "match"),
    [
        ({"flight": [0.5, 0.5]}, "keys"),
        ([0.5, 0.5], "dict"),
        ({"flight": [0.5, 0.5, 0.5], "ris": [0, 1, 2, 3]}, r"flight'\] must have shape"),
        ({"flight": [0.5, np.nan], "ris": [0, 1, 2, 3]}, "finite"),
        ({"flight": [0.5, 1.2], "ris": [0, 1, 2, 3]}, r"\[0, 1\]"),
        ({"flight": [0.5, 0.5], "ris": [0, 1, 2]}, r"ris'\] must have shape \(4,\)"),
        ({"flight": [0.5, 0.5], "ris": [0, 1, 2, 8]}, "got 8 at index"),
        ({"flight": [0.5, 0.5], "ris": [0, 1, 2, -1]}, "must lie in"),
        ({"flight": [0.5, 0.5], "ris": [0, 1, 2, 1.5]}, "integer"),
    ],
)
@pytest.mark.parametrize("wrapper", WRAPPERS)
def test_reverse_action_bad_dicts_raise(wrapper, action, match):
    env = make(wrapper, **SMALL)
    with pytest.raises(ValueError, match=match):
        env.reverse_action(action)


def test_helper_bad_arguments_raise():
    with pytest.raises(ValueError, match="phase_levels"):
        phase_index([0.5], 1)
    with pytest.raises(ValueError, match="phase_levels"):
        phase_value([0], True)
    with pytest.raises(ValueError, match="finite"):
        phase_index([0.5, np.nan], 8)
    with pytest.raises(ValueError, match="must lie in"):
        phase_value([0, 8], 8)
    with pytest.raises(ValueError, match="integer"):
        phase_value([0.5], 8)
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 2\)"):
        bins_to_flight([0, 1, 2], 8, 3)
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 2\)"):
        flight_to_bins(0.5, 8, 3)
    with pytest.raises(ValueError, match="n_speeds"):
        flight_to_bins([0.5, 0.5], 8, 1)


@pytest.mark.parametrize("wrapper", WRAPPERS)
def test_non_hybrid_env_is_rejected(wrapper):
    with pytest.raises(ValueError, match="action_space"):
        wrapper(gym.make("CartPole-v1"))


# ---------------------------------------------------------------------------
# DiscretizeHybridAction: documented bins
# ---------------------------------------------------------------------------
def test_discretize_bins_as_documented():
    env = make(DiscretizeHybridAction, **SMALL)  # 8 headings, 3 speeds
    expected_heading = [0.0, 0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875]
    expected_speed = [0.0, 0.5, 1.0]
    ris = np.array([7, 0, 3, 5])
    for k in range(8):
        for s in range(3):
            out = env.action(np.array([k, s, *ris]))
            np.testing.assert_array_equal(out["flight"], np.float32([expected_heading[k], expected_speed[s]]))
            np.testing.assert_array_equal(out["ris"], ris)  # passed through
            assert env.env.action_space.contains(out)
            np.testing.assert_array_equal(env.reverse_action(out), [k, s, *ris])  # exact on the grid
    env5 = make(DiscretizeHybridAction, {"n_headings": 1, "n_speeds": 5}, **SMALL)
    np.testing.assert_array_equal(env5.bins_to_flight([[0, 0], [0, 1], [0, 4]]), [[0, 0], [0, 0.25], [0, 1]])


def test_discretize_reverse_maps_to_nearest_bins():
    env = make(DiscretizeHybridAction, **SMALL)
    flight = np.array([[0.99, 0.74], [1.0, 0.76], [0.06, 0.24], [0.0625, 0.25], [0.3, 1.0]])
    # yaw is circular: 0.99 and 1.0 of a turn are heading 0; ties (0.0625 * 8 = 0.5, 0.25 * 2) round up
    np.testing.assert_array_equal(env.flight_to_bins(flight), [[0, 1], [0, 2], [0, 0], [1, 1], [2, 2]])
    out = env.reverse_action({"flight": np.float32([0.99, 0.74]), "ris": np.array([1, 2, 3, 4])})
    np.testing.assert_array_equal(out, [0, 1, 1, 2, 3, 4])


def test_discretize_drives_the_uav():
    """Heading 2 of 8 (yaw pi / 2) at full speed moves the UAV v_max = 12 m along +y."""
    env = make(DiscretizeHybridAction, **SMALL)
    _, info = env.reset(seed=0)
    start = info["uav_position"].copy()
    _, _, _, _, info = env.step(np.array([2, 2, 0, 0, 0, 0]))
    np.testing.assert_allclose(info["uav_position"] - start, [0.0, 12.0, 0.0], atol=1e-9)
    _, _, _, _, info = env.step(np.array([4, 1, 0, 0, 0, 0]))  # yaw pi, half speed: 6 m along -x
    np.testing.assert_allclose(info["uav_position"] - start, [-6.0, 12.0, 0.0], atol=1e-9)


def test_discretize_on_a_cartesian_env_moves_as_on_a_polar_env():
    """The grid stays polar; on a cartesian env each bin is the same move in cartesian form."""
    polar = make(DiscretizeHybridAction, **SMALL)
    cartesian = make(DiscretizeHybridAction, flight="cartesian", **SMALL)
    assert (polar.flight_form, cartesian.flight_form) == ("polar", "cartesian")
    assert cartesian.action_space == polar.action_space
    ris = np.array([1, 2, 3, 4])
    for k in range(8):
        for s in range(3):
            out = cartesian.action(np.array([k, s, *ris]))
            assert out["flight"].dtype == np.float32 and cartesian.env.action_space.contains(out)
            angle = 2 * np.pi * k / 8
            expected = 0.5 + 0.5 * (s / 2) * np.array([np.cos(angle), np.sin(angle)])
            np.testing.assert_allclose(out["flight"], expected, atol=1e-7)
            # exact on the grid; a hover (s = 0) is bin (0, 0) whatever its heading
            np.testing.assert_array_equal(cartesian.reverse_action(out), [k if s else 0, s, *ris])
    np.testing.assert_array_equal(
        cartesian.flight_to_bins([[0.5, 0.5], [1.0, 0.52], [0.99, 0.5]]), [[0, 0], [0, 2], [0, 2]]
    )
    # same bins, same UAV path (up to the float32 rounding of the cartesian action)
    _, info_p = polar.reset(seed=0)
    _, info_c = cartesian.reset(seed=0)
    # the waypoint form too (a target point 2^-24 of the area off in float32: atol 2 mm)
    waypoint = make(DiscretizeHybridAction, flight="waypoint", **SMALL)
    waypoint.reset(seed=0)
    for k in range(8):
        for s in range(3):
            out = waypoint.action(np.array([k, s, *ris]))
            assert waypoint.env.action_space.contains(out)
            np.testing.assert_array_equal(waypoint.reverse_action(out), [k if s else 0, s, *ris])
    rng = np.random.default_rng(0)
    for _ in range(28):  # then two more slots of the horizon T = 30
        action = np.array([rng.integers(8), rng.integers(3), 0, 0, 0, 0])
        _, r_p, _, _, info_p = polar.step(action)
        _, r_c, _, _, info_c = cartesian.step(action)
        np.testing.assert_allclose(info_c["uav_position"], info_p["uav_position"], rtol=0, atol=1e-4)
        assert r_c == pytest.approx(r_p, rel=1e-5)
        _, _, _, _, info_w = waypoint.step(action)
        np.testing.assert_allclose(info_w["uav_position"], info_p["uav_position"], rtol=0, atol=2e-3)
    _, _, _, _, info_c = cartesian.step(np.array([2, 2, 0, 0, 0, 0]))  # north at v_max
    start = info_c["uav_position"]
    _, _, _, _, info_c = cartesian.step(np.array([3, 2, 0, 0, 0, 0]))  # north-west at v_max
    np.testing.assert_allclose(
        info_c["uav_position"] - start, [-12 / np.sqrt(2), 12 / np.sqrt(2), 0.0], atol=1e-5
    )


def test_check_env_passes_on_the_cartesian_env_and_its_wrappers():
    gym_check_env(gym.make("SAGIN-Hotspot-v0", flight="cartesian", **SMALL).unwrapped, skip_render_check=True)
    for wrapper in WRAPPERS:
        env = make(wrapper, flight="cartesian", **SMALL)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*is different from the unwrapped version.*")
            gym_check_env(env, skip_render_check=True)


@pytest.mark.parametrize(
    ("action", "match"),
    [
        (np.array([8, 0, 0, 0, 0, 0]), "got 8 at index \\[0\\], where n = 8"),
        (np.array([0, 3, 0, 0, 0, 0]), "got 3 at index \\[1\\], where n = 3"),
        (np.array([0, 0, 0, 0, 0, 8]), "got 8 at index \\[5\\]"),
        (np.array([0, -1, 0, 0, 0, 0]), "must lie in"),
        (np.array([0.5, 0, 0, 0, 0, 0]), "integer"),
        (np.array([np.nan, 0, 0, 0, 0, 0]), "integer"),
        (np.array([0, 0, 0, 0, 0]), r"shape \(6,\), got \(5,\)"),
        (np.array([True, False, False, False, False, False]), "integer"),
    ],
)
def test_discretize_bad_actions_raise(action, match):
    env = make(DiscretizeHybridAction, **SMALL)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.action(action)
    with pytest.raises(ValueError, match=match):
        env.step(action)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_headings": 0}, "n_headings"),
        ({"n_headings": 2.5}, "n_headings"),
        ({"n_headings": True}, "n_headings"),
        ({"n_speeds": 1}, "n_speeds"),
        ({"n_speeds": "3"}, "n_speeds"),
    ],
)
def test_discretize_bad_constructor_args_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make(DiscretizeHybridAction, kwargs)


# ---------------------------------------------------------------------------
# FlattenHybridVectorAction: the batched FlattenHybridAction
# ---------------------------------------------------------------------------
def test_vector_flatten_spaces_and_rows_match_the_single_wrapper():
    envs = FlattenHybridVectorAction(SAGINVectorEnv(num_envs=3, **SMALL))
    single = make(FlattenHybridAction, **SMALL)
    assert envs.single_action_space == single.action_space == gym.spaces.Box(0.0, 1.0, (6,), np.float32)
    assert envs.action_space.shape == (3, 6)
    boxes = np.random.default_rng(0).uniform(0.0, 1.0, size=(3, 6))
    boxes[0, 2:] = [0.0, 1.0, 0.5, 1 / 14]  # a level, the edges, a tie (0.5 x 7 = 3.5 rounds up)
    batched = envs.actions(boxes)
    assert batched["flight"].dtype == np.float32 and batched["ris"].dtype == np.int64
    for row, box in enumerate(boxes):
        one = single.action(box)
        np.testing.assert_array_equal(batched["flight"][row], one["flight"])
        np.testing.assert_array_equal(batched["ris"][row], one["ris"])
    np.testing.assert_array_equal(batched["ris"][0], [0, 7, 4, 1])


def test_vector_flatten_one_copy_steps_as_the_single_wrapper():
    """B = 1 and one seed: the batched wrapper steps exactly as the wrapped single env."""
    envs = FlattenHybridVectorAction(SAGINVectorEnv(num_envs=1, **SMALL, horizon=5))
    single = make(FlattenHybridAction, **SMALL, horizon=5)
    obs_v, _ = envs.reset(seed=11)
    obs_s, _ = single.reset(seed=11)
    np.testing.assert_array_equal(obs_v[0], obs_s)
    rng = np.random.default_rng(5)
    for _ in range(5):
        box = rng.uniform(0.0, 1.0, size=6).astype(np.float32)
        obs_v, reward_v, _, trunc_v, _ = envs.step(box[None])
        obs_s, reward_s, _, trunc_s, _ = single.step(box)
        np.testing.assert_array_equal(obs_v[0], obs_s)
        assert reward_v[0] == reward_s and trunc_v[0] == trunc_s
    assert trunc_s


@pytest.mark.parametrize(
    ("boxes", "match"),
    [
        (np.zeros((2, 6)), r"shape \(3, 6\), got \(2, 6\)"),
        (np.zeros(6), r"shape \(3, 6\), got \(6,\)"),
        (np.full((3, 6), 1.5), r"\[0, 1\]"),
        (np.full((3, 6), np.nan), "finite"),
        ([["a"] * 6] * 3, "numeric"),
    ],
)
def test_vector_flatten_bad_actions_raise(boxes, match):
    envs = FlattenHybridVectorAction(SAGINVectorEnv(num_envs=3, **SMALL))
    envs.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        envs.step(boxes)


def test_vector_flatten_rejects_a_non_hybrid_vector_env():
    with pytest.raises(ValueError, match="action_space"):
        FlattenHybridVectorAction(gym.make_vec("CartPole-v1", num_envs=2, vectorization_mode="sync"))
