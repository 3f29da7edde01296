"""make_federation: heterogeneous node profiles and the master's virtual env (docs/design.md sec. 3.6)."""

from __future__ import annotations

import dataclasses
import json
import re

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sagin_envs
from sagin_envs import Federation, Heterogeneity, HotspotProfile, NodeStatistics, make_federation
from sagin_envs.federation import (
    VirtualPerturbation,
    VirtualProfileSampler,
    collect_node_statistics,
    pool_statistics,
)

HALF = 500.0  # paper area half-width (m)


@pytest.fixture(scope="module")
def federation() -> Federation:
    return make_federation(5, seed=0)


def test_profiles_are_deterministic_in_the_seed():
    first, again, other = make_federation(5, seed=0), make_federation(5, seed=0), make_federation(5, seed=1)
    assert first.profiles == again.profiles
    assert all(a != b for a, b in zip(first.profiles, other.profiles))
    # node n depends only on (seed, n): a smaller federation is a prefix of a larger one
    assert make_federation(3, seed=0).profiles == first.profiles[:3]


def test_profiles_differ_between_nodes(federation):
    assert federation.n_nodes == 5
    centres = np.array([p.center for p in federation.profiles])
    spreads = np.array([p.spread for p in federation.profiles])
    fas = np.array([p.fas_ratio for p in federation.profiles])
    active = np.array([p.activation_prob for p in federation.profiles])
    distance = np.linalg.norm(centres[:, None] - centres[None], axis=-1)
    assert distance[np.triu_indices(5, 1)].min() > 20.0  # metres between any two cluster centres
    assert spreads.std(axis=0).min() > 10.0
    assert fas.std() > 0.05 and active.std() > 0.02
    assert len(set(federation.profiles)) == 5


def test_documented_heterogeneity_ranges_hold():
    profiles = make_federation(300, seed=7).profiles
    centres = np.array([p.center for p in profiles])
    spreads = np.array([p.spread for p in profiles])
    fas = np.array([p.fas_ratio for p in profiles])
    active = np.array([p.activation_prob for p in profiles])
    # module docstring: centre U[-0.5, 0.5] X, spread U[0.1, 0.4] X, 0.5 + U[-0.3, 0.3], 0.8 + U[-0.15, 0.15]
    for values, low, high in (
        (centres, -0.5 * HALF, 0.5 * HALF),
        (spreads, 0.1 * HALF, 0.4 * HALF),
        (fas, 0.2, 0.8),
        (active, 0.65, 0.95),
    ):
        assert values.min() >= low and values.max() <= high
        # uniform draws fill the range: 300 draws come within 3% of either end
        width = high - low
        assert values.min() < low + 0.03 * width and values.max() > high - 0.03 * width


def test_custom_and_homogeneous_heterogeneity():
    fed = make_federation(3, seed=0, heterogeneity=Heterogeneity.homogeneous())
    assert all(p == HotspotProfile() for p in fed.profiles)
    narrow = Heterogeneity(
        center_fraction=0.0, spread_fraction=(0.2, 0.2), fas_ratio=1.0, fas_ratio_jitter=0.5
    )
    fed = make_federation(4, seed=3, heterogeneity=narrow, area=(200.0, 100.0))
    for profile in fed.profiles:
        assert profile.center == (0.0, 0.0)
        assert profile.spread == pytest.approx((40.0, 20.0))
        assert 0.5 <= profile.fas_ratio <= 1.0  # clipped to [0, 1]


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"center_fraction": 1.5}, "center_fraction"),
        ({"spread_fraction": (0.4, 0.1)}, "spread_fraction"),
        ({"spread_fraction": (0.0, 0.1)}, "spread_fraction"),
        ({"spread_fraction": 0.3}, "spread_fraction"),
        ({"fas_ratio_jitter": -0.1}, "fas_ratio_jitter"),
        ({"activation_prob": 2.0}, "activation_prob"),
        ({"fas_ratio": float("nan")}, "fas_ratio"),
    ],
)
def test_heterogeneity_validation_names_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=re.escape(name)):
        Heterogeneity(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"n_hotspots": 0}, "n_hotspots"),
        ({"n_hotspots": 2.5}, "n_hotspots"),
        ({"n_hotspots": True}, "n_hotspots"),
        ({"seed": -1}, "seed"),
        ({"heterogeneity": "wide"}, "heterogeneity"),
        ({"statistics_episodes": 0}, "statistics_episodes"),
        ({"virtual_mixture": "blend"}, "virtual_mixture"),
        ({"n_users": 0}, "n_users"),
        ({"link_budget": "optimistic"}, "link_budget"),
        ({"flight": "polarish"}, "flight must be one of ['polar', 'cartesian', 'waypoint']"),
        ({"fas_ratio": 0.3}, "fas_ratio"),
        ({"profile": HotspotProfile()}, "profile"),
    ],
)
def test_make_federation_validation_names_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=re.escape(name)):
        make_federation(**kwargs)


def test_unknown_env_argument_is_rejected():
    with pytest.raises(TypeError, match="n_userz"):
        make_federation(2, n_userz=3)


def test_node_envs_run_their_own_profile(federation):
    env = federation.make_env(2)
    assert env.spec.id == "SAGIN-Hotspot-v0" and federation.env_id == "SAGIN-Hotspot-v0"
    assert env.unwrapped.profile == federation.profiles[2]
    vec = federation.make_vec_env(1, 8)
    assert isinstance(vec, sagin_envs.SAGINVectorEnv) and vec.num_envs == 8
    assert vec.profiles == [federation.profiles[1]] * 8
    # shared env arguments and per-call overrides reach the env
    fed = make_federation(2, seed=0, link_budget="physical", n_users=4)
    assert fed.make_env(0).unwrapped.config.link_budget == "physical"
    assert fed.make_vec_env(1, 2).config.n_users == 4
    assert fed.make_env(0, n_users=6).unwrapped.config.n_users == 6
    assert fed.make_env(0, render_mode="rgb_array").render_mode == "rgb_array"
    for bad in (5, -1, 1.0):
        with pytest.raises(ValueError, match=r"n must be a node index in \[0, 4\]"):
            federation.make_env(bad)
    with pytest.raises(ValueError, match="num_envs"):
        federation.make_vec_env(0, 0)


def test_check_env_passes_on_node_and_virtual_envs(federation):
    check_env(federation.make_env(0).unwrapped, skip_render_check=True)
    check_env(federation.make_virtual_env().unwrapped, skip_render_check=True)
    vec = federation.make_virtual_vec_env(3)
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (3, 56) and vec.observation_space.contains(obs)
    obs, reward, terminated, truncated, _ = vec.step(vec.action_space.sample())
    assert reward.shape == (3,) and not terminated.any() and not truncated.any()


def test_node_statistics_hold_no_raw_state(federation):
    stats = federation.node_statistics()
    assert len(stats) == 5 and all(isinstance(s, NodeStatistics) for s in stats)
    names = {f.name for f in dataclasses.fields(NodeStatistics)}
    assert names == {
        "mean",
        "covariance",
        "fas_ratio",
        "activation_rate",
        "n_samples",
        "n_activation_samples",
    }
    for s in stats:
        report = s.as_dict()
        json.dumps(report)  # plain numbers only
        assert np.shape(report["mean"]) == (2,) and np.shape(report["covariance"]) == (2, 2)
        assert isinstance(s.fas_ratio, float) and isinstance(s.activation_rate, float)
        # 20 episodes x K = 10 users, 20 x T = 30 x 10 activations; nothing scales with them
        assert (s.n_samples, s.n_activation_samples) == (200, 6000)
        sizes = [np.size(v) for v in report.values()]
        assert sum(sizes) == 2 + 4 + 4


def test_node_statistics_describe_the_node_profile(federation):
    for profile, s in zip(federation.profiles, federation.node_statistics()):
        # 200 users: centre within 4 standard errors, spread within 25% (edge clipping shrinks it)
        standard_error = np.asarray(profile.spread) / np.sqrt(200)
        assert np.all(np.abs(np.subtract(s.mean, profile.center)) < 4 * standard_error)
        assert np.all(np.abs(np.asarray(s.std) / profile.spread - 1) < 0.25)
        assert abs(s.fas_ratio - profile.fas_ratio) < 0.12
        assert abs(s.activation_rate - profile.activation_prob) < 0.03


def test_node_statistics_are_seeded_and_cached():
    first, again = make_federation(3, seed=4), make_federation(3, seed=4)
    assert first.node_statistics() == again.node_statistics()
    assert first.node_statistics() is not first._statistics  # a copy of the cached list
    assert first.node_statistics() == first.node_statistics()
    assert make_federation(3, seed=5).node_statistics() != first.node_statistics()


def test_collect_node_statistics_on_a_single_env():
    env = gym.make("SAGIN-Hotspot-v0", n_users=3, horizon=4)
    stats = collect_node_statistics(env, episodes=5, seed=2)
    assert (stats.n_samples, stats.n_activation_samples) == (15, 60)
    assert stats == collect_node_statistics(env, episodes=5, seed=2)
    with pytest.raises(ValueError, match="episodes"):
        collect_node_statistics(env, episodes=0)
    with pytest.raises(ValueError, match="num_envs"):
        collect_node_statistics(sagin_envs.SAGINVectorEnv(4), episodes=5)


def test_pool_statistics_equals_the_statistics_of_all_samples():
    rng = np.random.default_rng(0)
    positions = rng.normal([10.0, -30.0, 0.0], [50.0, 80.0, 1.0], size=(12, 10, 3))
    fas = rng.random((12, 10)) < 0.4
    active = rng.random((30, 12, 10)) < 0.7
    splits = ((0, 3), (3, 8), (8, 12))
    parts = [NodeStatistics.from_samples(positions[a:b], fas[a:b], active[:, a:b]) for a, b in splits]
    whole = NodeStatistics.from_samples(positions, fas, active)
    pooled = pool_statistics(parts)
    assert pooled.n_samples == whole.n_samples and pooled.n_activation_samples == whole.n_activation_samples
    np.testing.assert_allclose(pooled.mean, whole.mean, rtol=1e-12)
    np.testing.assert_allclose(pooled.covariance, whole.covariance, rtol=1e-10)
    assert pooled.fas_ratio == pytest.approx(whole.fas_ratio)
    assert pooled.activation_rate == pytest.approx(whole.activation_rate)
    with pytest.raises(ValueError, match="statistics"):
        pool_statistics([])


def test_virtual_env_draws_a_new_profile_every_episode(federation):
    env = federation.make_virtual_env()
    seen = []
    env.reset(seed=0)
    for _ in range(10):
        seen.append(env.unwrapped.simulator.profiles[0])
        env.reset()
    assert len(set(seen)) == 10
    assert all(p not in federation.profiles for p in seen)  # perturbed, never a node's profile
    env.reset(seed=3)
    first = env.unwrapped.simulator.profiles[0]
    env.reset(seed=3)
    assert env.unwrapped.simulator.profiles[0] == first  # repeatable from the reset seed
    # each copy of the virtual vector env draws its own profile
    vec = federation.make_virtual_vec_env(6)
    vec.reset(seed=0)
    assert len(set(vec.simulator.profiles)) == 6


@pytest.mark.parametrize("mixture", ["nodes", "pooled"])
def test_virtual_env_statistics_match_the_pooled_node_statistics(mixture):
    fed = make_federation(5, seed=0, virtual_mixture=mixture)
    pooled = pool_statistics(fed.node_statistics())
    virtual = collect_node_statistics(fed.make_virtual_vec_env(400), episodes=400, seed=11)
    # 4000 virtual users: mean within 12 m (about 5 standard errors), per-axis std within 5%,
    # FAS ratio within 0.03 and activation rate within 0.01 (the perturbations are zero-mean)
    assert np.abs(np.subtract(virtual.mean, pooled.mean)).max() < 12.0
    assert np.abs(np.asarray(virtual.std) / pooled.std - 1).max() < 0.05
    assert abs(virtual.fas_ratio - pooled.fas_ratio) < 0.03
    assert abs(virtual.activation_rate - pooled.activation_rate) < 0.01
    if mixture == "nodes":  # the mixture of clusters also keeps the x-y correlation
        scale = np.sqrt(pooled.covariance[0][0] * pooled.covariance[1][1])
        assert abs(virtual.covariance[0][1] - pooled.covariance[0][1]) < 0.1 * scale


def test_virtual_sampler_is_built_from_statistics_only(federation):
    stats = tuple(federation.node_statistics())
    sampler = VirtualProfileSampler(stats, area=(HALF, HALF))
    assert sampler == federation.virtual_profile_sampler()
    rng = np.random.default_rng(0)
    profiles = [sampler(rng) for _ in range(200)]
    centres = np.array([p.center for p in profiles])
    assert np.all(np.abs(centres) <= HALF)
    # every draw lies within the documented perturbation of one node's report
    for profile in profiles:
        close = [
            np.all(np.abs(np.subtract(profile.center, s.mean)) <= 0.05 * HALF + 1e-9)
            and np.all(np.abs(np.asarray(profile.spread) / s.std - 1) <= 0.1 + 1e-9)
            and abs(profile.fas_ratio - s.fas_ratio) <= 0.05 + 1e-9
            and abs(profile.activation_prob - s.activation_rate) <= 0.05 + 1e-9
            for s in stats
        ]
        assert any(close)
    still = VirtualProfileSampler(stats[:1], (HALF, HALF), VirtualPerturbation(0.0, 0.0, 0.0, 0.0))
    assert still(rng).center == pytest.approx(stats[0].mean)


@pytest.mark.parametrize(
    ("build", "name"),
    [
        (lambda s: VirtualProfileSampler((), (HALF, HALF)), "statistics"),
        (lambda s: VirtualProfileSampler(s, (HALF, -1.0)), "area"),
        (lambda s: VirtualProfileSampler(s, (HALF, HALF), mixture="mean"), "mixture"),
        (lambda s: VirtualPerturbation(spread_jitter=1.0), "spread_jitter"),
        (lambda s: VirtualPerturbation(center_jitter=-0.1), "center_jitter"),
        (lambda s: NodeStatistics((0.0, 0.0), ((1.0, 0.0), (0.0, 1.0)), 1.5, 0.5, 10, 10), "fas_ratio"),
        (lambda s: NodeStatistics((0.0, 0.0), ((1.0, 2.0), (0.0, 1.0)), 0.5, 0.5, 10, 10), "covariance"),
        (lambda s: NodeStatistics((0.0, 0.0), ((1.0, 0.0), (0.0, 1.0)), 0.5, 0.5, 0, 10), "n_samples"),
    ],
)
def test_virtual_parts_validate_their_inputs(federation, build, name):
    with pytest.raises(ValueError, match=re.escape(name)):
        build(tuple(federation.node_statistics()))


def test_federation_can_be_built_directly():
    fed = Federation(profiles=[HotspotProfile(center=(100.0, 0.0))], env_kwargs={"n_users": 3})
    assert fed.n_nodes == 1 and fed.config.n_users == 3
    assert fed.make_env(0).unwrapped.profile.center == (100.0, 0.0)
    with pytest.raises(ValueError, match="profiles"):
        Federation(profiles=[])


def test_node_report_is_what_node_statistics_holds_and_needs_only_that_node():
    fresh = make_federation(n_hotspots=3, seed=4, statistics_episodes=3)
    reports = [fresh.node_report(n) for n in range(3)]  # each from its own env alone
    assert fresh._statistics is None
    assert reports == make_federation(n_hotspots=3, seed=4, statistics_episodes=3).node_statistics()
    assert reports[0] != reports[1]
    with pytest.raises(ValueError, match=r"node index in \[0, 2\]"):
        fresh.node_report(3)


class _RecordUAV(gym.Wrapper):
    """Keeps every ``uav_position`` the statistics rollout sees."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.positions: list[np.ndarray] = []

    def step(self, action):
        out = self.env.step(action)
        self.positions.append(out[-1]["uav_position"].copy())
        return out


def test_statistics_rollouts_hover_in_both_flight_forms():
    """The rollouts hover in the env's own form, and the statistics do not depend on the form."""
    kwargs = {"n_users": 3, "horizon": 4, "uav_start": (100.0, -50.0)}
    reports = {}
    for form in ("polar", "cartesian"):
        env = _RecordUAV(gym.make("SAGIN-Hotspot-v0", flight=form, **kwargs))
        reports[form] = collect_node_statistics(env, episodes=3, seed=2)
        np.testing.assert_array_equal(np.array(env.positions)[:, :2], [[100.0, -50.0]] * 12)
        vec = sagin_envs.SAGINVectorEnv(3, flight=form, **kwargs)
        assert collect_node_statistics(vec, episodes=3, seed=2).n_samples == 9
        np.testing.assert_array_equal(vec.simulator.uav[:, :2], [[100.0, -50.0]] * 3)  # after the last slot
    assert reports["cartesian"] == reports["polar"]
    polar, cartesian = make_federation(3, seed=1), make_federation(3, seed=1, flight="cartesian")
    assert (
        cartesian.config.flight == "cartesian"
        and cartesian.make_env(0).unwrapped.config.flight == "cartesian"
    )
    assert cartesian.make_vec_env(1, 2).config.flight == "cartesian"
    assert cartesian.make_virtual_env().unwrapped.config.flight == "cartesian"
    assert cartesian.node_statistics() == polar.node_statistics()
