"""Spatial model (paper Sec. II.A): users, UAV kinematics (C1-C4), LEO orbit and handover rules."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from sagin_envs.config import HotspotProfile, SystemConfig
from sagin_envs.geometry import (
    ElevationHandover,
    PaperHandover,
    flight_action,
    flight_displacement,
    fly,
    hover_action,
    make_handover,
    sample_activation,
    sample_users,
    satellite_position,
)

PAPER = SystemConfig()


def test_users_follow_the_profile_cluster() -> None:
    rng = np.random.default_rng(0)
    config = SystemConfig(n_users=4000, area=(5000.0, 5000.0))  # wide area: no clipping
    profiles = [
        HotspotProfile(center=(100.0, -50.0), spread=(30.0, 80.0), fas_ratio=0.2),
        HotspotProfile(center=(-200.0, 300.0), spread=(10.0, 10.0), fas_ratio=0.9),
    ]
    positions, fas = sample_users(rng, profiles, config)
    assert positions.shape == (2, 4000, 3) and fas.shape == (2, 4000) and fas.dtype == np.bool_
    assert np.all(positions[..., 2] == 0.0)
    for b, profile in enumerate(profiles):
        xy = positions[b, :, :2]
        # mean within 4 standard errors, std within 5 %, Gaussian marginals (KS)
        np.testing.assert_allclose(
            xy.mean(axis=0), profile.center, atol=4 * max(profile.spread) / math.sqrt(4000)
        )
        np.testing.assert_allclose(xy.std(axis=0), profile.spread, rtol=0.05)
        for axis in range(2):
            z = (xy[:, axis] - profile.center[axis]) / profile.spread[axis]
            assert stats.kstest(z, "norm").pvalue > 0.01
        # FAS flags are Bernoulli(fas_ratio)
        assert stats.binomtest(int(fas[b].sum()), 4000, profile.fas_ratio).pvalue > 0.01


def test_users_are_clipped_to_the_area() -> None:
    rng = np.random.default_rng(1)
    config = SystemConfig(n_users=500, area=(100.0, 50.0))
    profile = HotspotProfile(center=(90.0, 0.0), spread=(300.0, 300.0))
    positions, _ = sample_users(rng, [profile], config)
    assert np.all(np.abs(positions[..., 0]) <= 100.0) and np.all(np.abs(positions[..., 1]) <= 50.0)
    assert np.any(positions[..., 0] == 100.0) and np.any(positions[..., 1] == -50.0)  # the edges are hit


def test_activation_is_bernoulli_per_copy() -> None:
    rng = np.random.default_rng(2)
    probs = np.array([0.0, 0.3, 0.8, 1.0])
    active = np.stack([sample_activation(rng, probs, 10) for _ in range(500)])  # (500, 4, 10)
    assert active.dtype == np.bool_ and active.shape == (500, 4, 10)
    assert not active[:, 0].any() and active[:, 3].all()
    for b in (1, 2):
        assert stats.binomtest(int(active[:, b].sum()), active[:, b].size, probs[b]).pvalue > 0.01


def test_fly_moves_by_yaw_and_distance() -> None:
    config = SystemConfig(v_max=12.0)
    start = np.array([[0.0, 0.0, 100.0]] * 5)
    flight = np.array([[0.0, 1.0], [0.25, 1.0], [0.5, 0.5], [0.75, 0.25], [1.0, 1.0]])
    moved = fly(start, flight, config)
    expected = [[12.0, 0.0], [0.0, 12.0], [-6.0, 0.0], [0.0, -3.0], [12.0, 0.0]]  # yaw 1.0 is a full turn
    np.testing.assert_allclose(moved[:, :2], expected, atol=1e-12)
    assert np.all(moved[:, 2] == 100.0)
    np.testing.assert_array_equal(start, [[0.0, 0.0, 100.0]] * 5)  # input untouched
    # no distance, no move; clipping at the area edge (C1, C2)
    np.testing.assert_array_equal(fly(start[:1], np.array([[0.3, 0.0]]), config), start[:1])
    edge = fly(np.array([[495.0, -498.0, 100.0]]), np.array([[0.875, 1.0]]), config)
    np.testing.assert_allclose(edge[0], [500.0, -500.0, 100.0])


CARTESIAN = SystemConfig(v_max=12.0, flight="cartesian")


def test_polar_fly_is_the_paper_formula_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    start = np.column_stack([rng.uniform(-400, 400, (64, 2)), np.full(64, 100.0)])
    flight = rng.random((64, 2))
    theta = np.mod(2.0 * np.pi * flight[:, 0], 2.0 * np.pi)
    distance = 12.0 * flight[:, 1]
    expected = start.copy()
    expected[:, 0] += distance * np.cos(theta)
    expected[:, 1] += distance * np.sin(theta)
    np.testing.assert_array_equal(fly(start, flight, PAPER), expected)


def test_flight_displacement_by_hand() -> None:
    half = 12.0 / math.sqrt(2.0)
    flight = np.array([[1.0, 0.5], [0.5, 0.0], [1.0, 1.0], [0.0, 0.0], [0.5, 0.5], [0.75, 0.5], [0.6, 0.3]])
    expected = [[12.0, 0.0], [0.0, -12.0], [half, half], [-half, -half], [0.0, 0.0], [6.0, 0.0], [2.4, -4.8]]
    np.testing.assert_allclose(flight_displacement(flight, CARTESIAN), expected, atol=1e-12)
    polar = np.array([[0.0, 1.0], [0.25, 0.5], [0.5, 0.25], [0.125, 1.0], [1.0, 1.0], [0.3, 0.0]])
    expected = [[12.0, 0.0], [0.0, 6.0], [-3.0, 0.0], [half, half], [12.0, 0.0], [0.0, 0.0]]
    np.testing.assert_allclose(flight_displacement(polar, PAPER), expected, atol=1e-12)


WAYPOINT = SystemConfig(v_max=12.0, flight="waypoint")


@pytest.mark.parametrize("form", ["polar", "cartesian", "waypoint"])
def test_flight_action_inverts_flight_displacement(form: str) -> None:
    config = PAPER.replace(flight=form)
    rng = np.random.default_rng(0)
    angle, length = rng.uniform(0, 2 * np.pi, 200), 12.0 * np.sqrt(rng.random(200))
    moves = np.column_stack([length * np.cos(angle), length * np.sin(angle)])
    moves[:4] = [[0.0, 0.0], [12.0, 0.0], [0.0, -12.0], [-12.0 / math.sqrt(2)] * 2]  # hover and |d| = v_max
    # the waypoint form encodes a move from where the UAV is (inside the area, so nothing is clipped)
    where = rng.uniform(-400.0, 400.0, (200, 2)) if form == "waypoint" else None
    action = flight_action(moves, config, where)
    assert action.shape == (200, 2) and np.all((action >= 0.0) & (action <= 1.0))
    np.testing.assert_allclose(flight_displacement(action, config, where), moves, atol=1e-9)
    # longer moves are capped at v_max in their direction (C3)
    far = moves[4:] * (50.0 / np.linalg.norm(moves[4:], axis=-1, keepdims=True))
    part = None if where is None else where[4:]
    capped = flight_displacement(flight_action(far, config, part), config, part)
    np.testing.assert_allclose(capped, far * (12.0 / 50.0), atol=1e-9)
    first = None if where is None else where[:1]
    np.testing.assert_allclose(
        flight_action(np.array([[30.0, -40.0]]), config, first),
        flight_action(np.array([[7.2, -9.6]]), config, first),
        atol=1e-12,
    )


def test_waypoint_flight_by_hand() -> None:
    where = np.array([[100.0, -50.0, 100.0], [100.0, -50.0, 100.0], [0.0, 0.0, 100.0], [0.0, 0.0, 100.0]])
    # targets: the area's centre, the UAV's own position, 5 m east, the north-east corner
    flight = np.array([[0.5, 0.5], [0.6, 0.45], [0.505, 0.5], [1.0, 1.0]])
    half = 12.0 / math.sqrt(2.0)
    expected = [
        [-100.0 * 12.0 / math.hypot(100, 50), 50.0 * 12.0 / math.hypot(100, 50)],
        [0, 0],
        [5, 0],
        [half, half],
    ]
    np.testing.assert_allclose(flight_displacement(flight, WAYPOINT, where), expected, atol=1e-9)
    np.testing.assert_allclose(hover_action(WAYPOINT, where[0]), [0.6, 0.45], atol=1e-12)
    with pytest.raises(ValueError, match=r'flight_displacement: flight="waypoint" needs the UAV position'):
        flight_displacement(flight, WAYPOINT)
    with pytest.raises(ValueError, match=r'flight_action: flight="waypoint" needs the UAV position'):
        hover_action(WAYPOINT)


def test_a_constant_waypoint_flies_there_and_stops() -> None:
    # 300 m away at 12 m per slot: 25 slots of full speed, then it hovers over the target
    position = np.array([[-300.0, 0.0, 100.0]])
    target = np.array([[0.5, 0.5]])  # the area's centre
    track = []
    for _ in range(30):
        position = fly(position, target, WAYPOINT)
        track.append(position[0, 0])
    np.testing.assert_allclose(np.diff(track[:25]), 12.0, atol=1e-9)
    np.testing.assert_allclose(track[24:], 0.0, atol=1e-9)


def test_hover_action_and_zero_v_max() -> None:
    np.testing.assert_array_equal(hover_action(PAPER), [0.0, 0.0])
    np.testing.assert_array_equal(hover_action(CARTESIAN), [0.5, 0.5])
    moves = np.array([[3.0, 4.0], [-1.0, 0.0]])
    np.testing.assert_array_equal(flight_action(moves, CARTESIAN.replace(v_max=0.0)), [[0.5, 0.5]] * 2)
    np.testing.assert_allclose(
        flight_action(moves, PAPER.replace(v_max=0.0)), [[math.atan2(4, 3) / (2 * np.pi), 0.0], [0.5, 0.0]]
    )
    # flight_action of the paper's hand cases (yaw of +y is a quarter turn; -y three quarters)
    np.testing.assert_allclose(
        flight_action(np.array([[0.0, 6.0], [0.0, -24.0]]), PAPER), [[0.25, 0.5], [0.75, 1.0]]
    )
    np.testing.assert_allclose(
        flight_action(np.array([[0.0, 6.0], [24.0, 0.0]]), CARTESIAN), [[0.5, 0.75], [1.0, 0.5]]
    )


def test_cartesian_fly_moves_at_most_v_max() -> None:
    start = np.array([[0.0, 0.0, 100.0]] * 4)
    flight = np.array([[1.0, 0.5], [0.5, 0.25], [1.0, 1.0], [0.5, 0.5]])
    half = 12.0 / math.sqrt(2.0)
    moved = fly(start, flight, CARTESIAN)
    np.testing.assert_allclose(moved[:, :2], [[12.0, 0.0], [0.0, -6.0], [half, half], [0.0, 0.0]], atol=1e-12)
    assert np.all(moved[:, 2] == 100.0)
    rng = np.random.default_rng(1)
    many = rng.random((10_000, 2))
    many[:4] = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]  # the corners ask for sqrt(2) v_max
    step = np.linalg.norm(fly(np.zeros((10_000, 3)), many, CARTESIAN)[:, :2], axis=-1)
    assert step.max() <= 12.0 + 1e-12  # C3
    np.testing.assert_allclose(step[:4], 12.0, rtol=1e-12)
    # clipped to the area like the polar flight (C1, C2)
    edge = fly(np.array([[495.0, -498.0, 100.0]]), np.array([[1.0, 0.0]]), CARTESIAN)
    np.testing.assert_allclose(edge[0], [500.0, -500.0, 100.0])


def test_unknown_flight_form_is_refused() -> None:
    with pytest.raises(
        ValueError, match=r"flight must be one of \['polar', 'cartesian', 'waypoint'\], got 'spherical'"
    ):
        SystemConfig(flight="spherical")


def test_satellite_position_is_on_the_orbit() -> None:
    angles = np.linspace(-0.2, 0.2, 9)
    positions = satellite_position(angles, PAPER)
    assert positions.shape == (9, 3)
    centre = np.array([0.0, 0.0, -PAPER.earth_radius])
    np.testing.assert_allclose(np.linalg.norm(positions - centre, axis=-1), PAPER.orbit_radius, rtol=1e-12)
    np.testing.assert_allclose(satellite_position(0.0, PAPER), [0.0, 0.0, 550e3], atol=1e-6)
    assert np.all(positions[:, 1] == 0.0)
    assert np.all(np.diff(positions[:, 0]) > 0)  # prograde: increasing angle moves east (+x)


def test_paper_handover_is_t_mod_delta_t() -> None:
    rule = make_handover(PAPER)
    assert isinstance(rule, PaperHandover)
    r_l = 6371e3 + 550e3
    delta_t = 2 * math.asin(500.0 / r_l) / 0.001076
    assert rule.duration == pytest.approx(delta_t, rel=1e-12)
    assert rule.duration == pytest.approx(0.1343, abs=1e-4)  # docs/design.md sec. 3.3: about 0.13 s
    assert rule.enter == pytest.approx(math.asin(-500.0 / r_l), rel=1e-12)
    t = np.arange(0, 30, 1.0)
    angle = rule.orbit_angle(t)
    np.testing.assert_allclose(angle, rule.enter + 0.001076 * np.mod(t, delta_t), rtol=1e-12)
    x = satellite_position(angle, PAPER)[:, 0]
    assert np.all(x >= -500.0 - 1e-6) and np.all(x <= 500.0 + 1e-6)  # always over the hotspot
    assert x[0] == pytest.approx(-500.0, abs=1e-6)


def test_elevation_handover_serves_above_the_mask() -> None:
    rule = make_handover(PAPER.replace(handover="elevation"))
    assert isinstance(rule, ElevationHandover)
    assert rule.duration == pytest.approx(270.0, rel=0.05)  # docs/design.md sec. 3.3: a pass of about 270 s

    def elevation_deg(t: np.ndarray) -> np.ndarray:
        p = satellite_position(rule.orbit_angle(t), PAPER)
        return np.degrees(np.arctan2(p[:, 2], np.abs(p[:, 0])))  # seen from the hotspot centre

    assert elevation_deg(np.array([0.0]))[0] == pytest.approx(25.0, abs=1e-6)
    assert elevation_deg(np.array([rule.duration - 1e-9]))[0] == pytest.approx(25.0, abs=1e-4)
    assert elevation_deg(np.array([rule.duration / 2]))[0] == pytest.approx(90.0, abs=1e-6)
    t = np.arange(0.0, 3 * rule.duration, 1.0)
    assert np.all(elevation_deg(t) >= 25.0 - 1e-6)
    # one satellite serves for a whole pass: over 30 one-second slots the angle grows steadily
    angle = rule.orbit_angle(np.arange(30.0))
    np.testing.assert_allclose(np.diff(angle), 0.001076, rtol=1e-9)


@pytest.mark.parametrize("handover", ["paper", "elevation"])
def test_observation_scale_covers_the_pass(handover: str) -> None:
    """The simulator's satellite x scale is the largest |x| of a pass, so obs[0] spans [-1, 1]."""
    from sagin_envs.simulator import HotspotSimulator

    config = PAPER.replace(handover=handover, n_users=1, n_elements=2)
    sim = HotspotSimulator(config, 1)
    rule = make_handover(config)
    t = np.linspace(0.0, rule.duration * (1 - 1e-9), 101)
    x = satellite_position(rule.orbit_angle(t), config)[:, 0]
    assert np.max(np.abs(x)) <= sim._satellite_x_scale * (1 + 1e-9)
    assert np.max(np.abs(x)) == pytest.approx(sim._satellite_x_scale, rel=1e-3)


def test_random_satellite_start_covers_the_whole_elevation_pass():
    """satellite_start='random' spreads episode starts over the pass; the default starts every episode at t = 0."""
    import gymnasium as gym

    import sagin_envs  # noqa: F401

    def first_x(**kwargs):
        env = gym.make("SAGIN-Hotspot-v0", handover="elevation", n_elements=4, horizon=2, **kwargs)
        return np.array([env.reset(seed=s)[1]["satellite_position"][0] for s in range(40)])

    fixed, spread = first_x(), first_x(satellite_start="random")
    assert np.ptp(fixed) == 0.0
    # a pass spans about +-1,000 km of ground track; random starts cover most of it
    assert spread.min() < -500e3 and spread.max() > 500e3


def test_unknown_satellite_start_is_refused():
    import pytest

    from sagin_envs.config import SystemConfig

    with pytest.raises(ValueError, match="satellite_start"):
        SystemConfig(satellite_start="middle")
