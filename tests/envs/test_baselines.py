"""Reference policies (docs/design.md sec. 3.7): valid actions, what each one does, and their ordering."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import sagin_envs
from sagin_envs import (
    REFERENCE_POLICIES,
    AlignedHoverPolicy,
    CSIOraclePolicy,
    HotspotProfile,
    RandomPolicy,
    evaluate_reference_policies,
    make_federation,
    make_policy,
    rollout,
)

NAMES = ["random", "aligned-hover", "csi-oracle"]


def test_registry_names():
    assert list(REFERENCE_POLICIES) == NAMES
    assert REFERENCE_POLICIES["csi-oracle"] is CSIOraclePolicy


@pytest.mark.parametrize("name", NAMES)
def test_actions_are_valid_for_the_single_and_the_vector_env(name):
    env = gym.make("SAGIN-Hotspot-v0")
    policy = make_policy(name, env, seed=0)
    obs, info = env.reset(seed=0)
    for _ in range(3):
        action = policy(obs, info)
        assert env.action_space.contains(action)
        obs, _, _, _, info = env.step(action)
    vec = sagin_envs.SAGINVectorEnv(4)
    policy = make_policy(name, vec, seed=0)
    obs, info = vec.reset(seed=0)
    for _ in range(3):
        action = policy(obs, info)
        assert action["flight"].shape == (4, 2) and action["ris"].shape == (4, 120)
        assert all(
            vec.single_action_space.contains({"flight": action["flight"][b], "ris": action["ris"][b]})
            for b in range(4)
        )
        obs, _, _, _, info = vec.step(action)


def test_random_policy_is_seeded():
    env = gym.make("SAGIN-Hotspot-v0")
    obs, info = env.reset(seed=0)
    first, again = RandomPolicy(env, seed=5)(obs, info), RandomPolicy(env, seed=5)(obs, info)
    np.testing.assert_array_equal(first["ris"], again["ris"])
    assert not np.array_equal(first["ris"], RandomPolicy(env, seed=6)(obs, info)["ris"])


def test_aligned_hover_flies_to_the_active_centroid_and_hovers():
    # everyone active and a tight cluster 112 m away: reached within 10 slots of 12 m
    profile = HotspotProfile(center=(100.0, -50.0), spread=(20.0, 20.0), activation_prob=1.0)
    env = gym.make("SAGIN-Hotspot-v0", profile=profile)
    policy = AlignedHoverPolicy(env)
    obs, info = env.reset(seed=1)
    centroid = info["user_positions"][:, :2].mean(axis=0)
    previous = info["uav_position"][:2]
    for t in range(30):
        action = policy(obs, info)
        assert np.all(action["ris"] == 0)
        obs, _, _, _, info = env.step(action)
        position = info["uav_position"][:2]
        assert np.linalg.norm(position - previous) <= 12.0 + 1e-9  # v_max
        gap = np.linalg.norm(centroid - position)
        assert gap == pytest.approx(max(np.linalg.norm(centroid) - 12.0 * (t + 1), 0.0), abs=1e-3)
        previous = position


def test_aligned_hover_matches_per_copy_in_the_vector_env():
    vec = sagin_envs.SAGINVectorEnv(5)
    single = AlignedHoverPolicy(gym.make("SAGIN-Hotspot-v0"))
    obs, info = vec.reset(seed=2)
    obs, *_ = vec.step(AlignedHoverPolicy(vec)(obs, info))
    batched = AlignedHoverPolicy(vec)(obs, None)
    for b in range(5):
        np.testing.assert_allclose(batched["flight"][b], single(obs[b], None)["flight"], atol=1e-6)


def _trajectory(env, policy, seed):
    obs, info = env.reset(seed=seed)
    positions, actions = [info["uav_position"]], []
    for _ in range(env.unwrapped.config.horizon):
        actions.append(policy(obs, info))
        obs, _, _, _, info = env.step(actions[-1])
        positions.append(info["uav_position"])
    return np.array(positions), actions


@pytest.mark.parametrize("name", ["aligned-hover", "csi-oracle"])
def test_policies_act_the_same_on_the_relative_observation(name):
    """They read the paper's part of s[t], which observation="relative" leaves as it is."""
    small = {"n_users": 4, "n_elements": 16, "phase_levels": 8, "horizon": 6}
    runs = []
    for observation in ("paper", "relative"):
        env = gym.make("SAGIN-Hotspot-v0", observation=observation, **small)
        paths, actions = _trajectory(env, make_policy(name, env), seed=3)
        runs.append((paths, actions))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    for a, b in zip(runs[0][1], runs[1][1]):
        np.testing.assert_array_equal(a["flight"], b["flight"])
        np.testing.assert_array_equal(a["ris"], b["ris"])


@pytest.mark.parametrize("name", ["aligned-hover", "csi-oracle"])
@pytest.mark.parametrize("seed", [0, 3])
def test_policies_fly_the_same_trajectory_in_both_flight_forms(name, seed):
    """The policies plan moves in metres and encode them in the env's form.

    Tolerance: the action is float32, so each slot's move carries the float32 rounding of its
    encoding (about 2^-24 v_max per axis in the polar and cartesian forms, a few um), accumulated
    over T = 30 slots; the waypoint form rounds a target point, 2^-24 of the 1,000 m area, about
    60 um per slot.
    """
    paths = {}
    for form in ("polar", "cartesian", "waypoint"):
        env = gym.make("SAGIN-Hotspot-v0", flight=form)
        paths[form], actions = _trajectory(env, make_policy(name, env), seed)
        assert all(env.action_space.contains(action) for action in actions)
    np.testing.assert_allclose(paths["cartesian"], paths["polar"], rtol=0, atol=1e-4)
    np.testing.assert_allclose(paths["waypoint"], paths["polar"], rtol=0, atol=2e-3)
    moved = np.linalg.norm(np.diff(paths["polar"][:, :2], axis=0), axis=-1)
    assert moved.max() > 11.9  # the episode does fly (at v_max = 12 m), not only hover


@pytest.mark.parametrize("form", ["cartesian", "waypoint"])
def test_policies_speak_the_other_forms_in_the_vector_env(form):
    vec = sagin_envs.SAGINVectorEnv(3, flight=form)
    obs, info = vec.reset(seed=1)
    for name in ("aligned-hover", "csi-oracle"):
        action = make_policy(name, vec)(obs, info)
        assert action["flight"].shape == (3, 2) and action["flight"].dtype == np.float32
        assert all(
            vec.single_action_space.contains({"flight": f, "ris": r}) for f, r in zip(*action.values())
        )
    made = gym.make_vec("SAGIN-Hotspot-v0", num_envs=2, vectorization_mode="vector_entry_point", flight=form)
    assert made.unwrapped.config.flight == form


def test_polar_encodings_are_unchanged():
    """Polar actions stay those of the paper-form code, bit for bit (stored results depend on them)."""
    env = gym.make("SAGIN-Hotspot-v0")
    obs, info = env.reset(seed=4)
    offset = AlignedHoverPolicy(env).centroid_offset(obs)
    yaw = np.mod(np.arctan2(offset[:, 1], offset[:, 0]) / (2.0 * np.pi), 1.0)
    step = np.minimum(np.linalg.norm(offset, axis=-1), 12.0) / 12.0
    np.testing.assert_array_equal(
        AlignedHoverPolicy(env)(obs, info)["flight"], np.stack([yaw, step], axis=-1)[0].astype(np.float32)
    )
    yaw, speed = np.meshgrid(np.arange(16) / 16, [0.5, 1.0], indexing="ij")
    expected = np.concatenate([np.zeros((1, 2)), np.stack([yaw.ravel(), speed.ravel()], axis=-1)])
    np.testing.assert_array_equal(CSIOraclePolicy(env).candidates, expected)
    cartesian = CSIOraclePolicy(gym.make("SAGIN-Hotspot-v0", flight="cartesian")).candidates
    np.testing.assert_array_equal(cartesian[0], [0.5, 0.5])  # hovering first
    # east at half and full speed, then north (heading 4 of 16) at half and full speed
    np.testing.assert_allclose(
        cartesian[[1, 2, 9, 10]], [[0.75, 0.5], [1.0, 0.5], [0.5, 0.75], [0.5, 1.0]], atol=1e-12
    )
    # the waypoint form's actions depend on where the UAV is: the same moves, encoded each slot
    waypoint = CSIOraclePolicy(gym.make("SAGIN-Hotspot-v0", flight="waypoint"))
    assert waypoint.candidates is None
    np.testing.assert_allclose(
        waypoint.moves[[0, 1, 2, 9, 10]], [[0, 0], [6, 0], [12, 0], [0, 6], [0, 12]], atol=1e-12
    )


def test_oracle_co_phases_the_ones_los():
    env = gym.make("SAGIN-Hotspot-v0")
    policy = CSIOraclePolicy(env)
    obs, info = env.reset(seed=0)
    for _ in range(5):
        action = policy(obs, info)
        lr = env.unwrapped.oracle_lr_channel()
        c = lr * np.exp(2j * np.pi * action["ris"] / 50)
        # quantised co-phasing keeps >= 99.5% of the coherent sum |c_m| (C = 50 levels)
        assert np.abs(c.sum()) >= 0.995 * np.abs(lr).sum()
        assert np.abs(c.sum()) > np.abs(lr.sum())  # beats equal phases
        obs, _, _, _, info = env.step(action)


def test_oracle_lookahead_defaults_and_validation():
    assert CSIOraclePolicy(gym.make("SAGIN-Hotspot-v0")).lookahead
    assert not CSIOraclePolicy(gym.make("SAGIN-Hotspot-v0", los="upa")).lookahead
    env = gym.make("SAGIN-Hotspot-v0")
    assert CSIOraclePolicy(env).candidates.shape == (33, 2)  # hover + 16 headings x 2 speeds
    for kwargs, name in (
        ({"headings": 0}, "headings"),
        ({"speeds": (0.0, 1.0)}, "speeds"),
        ({"refinements": -1}, "refinements"),
        ({"grid": 1}, "grid"),
    ):
        with pytest.raises(ValueError, match=name):
            CSIOraclePolicy(env, **kwargs)


def test_policies_reject_other_envs():
    with pytest.raises(ValueError, match="SAGIN-Hotspot-v0"):
        AlignedHoverPolicy(gym.make("CartPole-v1"))


def test_make_policy_lists_the_valid_names():
    with pytest.raises(ValueError, match=r"\['random', 'aligned-hover', 'csi-oracle'\]"):
        make_policy("greedy", gym.make("SAGIN-Hotspot-v0"))


def test_rollout_reports_per_slot_rates():
    env = gym.make("SAGIN-Hotspot-v0", horizon=6)
    out = rollout(env, AlignedHoverPolicy(env), seed=0)
    assert out["rate_kbps"].shape == (6,) and out["steps"] == 6
    assert out["total_reward"] == pytest.approx(out["rate_kbps"].sum())
    assert out["mean_rate_kbps"] == pytest.approx(out["rate_kbps"].mean())
    again = rollout(env, AlignedHoverPolicy(env), seed=0)
    np.testing.assert_array_equal(out["rate_kbps"], again["rate_kbps"])
    vec = sagin_envs.SAGINVectorEnv(3, horizon=6)
    out = rollout(vec, CSIOraclePolicy(vec), seed=0)
    assert out["rate_kbps"].shape == (6, 3) and out["mean_rate_kbps"].shape == (3,)
    assert out["total_reward"] == pytest.approx(out["rate_kbps"].sum(axis=0))


@pytest.mark.parametrize("link_budget", ["paper", "physical"])
def test_oracle_beats_aligned_hover_beats_random(link_budget):
    """Paired evaluation, 8 episodes per node of the default federation (seed 0).

    Measured (paper): random 6.66, aligned-hover 927, csi-oracle 990 kbps; oracle / aligned
    per node 1.058-1.088 and aligned / random about 140 at both link budgets.
    """
    federation = make_federation(5, seed=0, link_budget=link_budget)
    rates = evaluate_reference_policies(federation, episodes=8, seed=0)
    assert set(rates) == set(NAMES) and all(v.shape == (5,) for v in rates.values())
    assert np.all(rates["csi-oracle"] >= 1.03 * rates["aligned-hover"])
    assert np.all(rates["aligned-hover"] >= 50.0 * rates["random"])
    scale = 1.0 if link_budget == "paper" else 1e-6  # the physical preset is 60 dB below
    assert 700.0 * scale < rates["aligned-hover"].mean() < 1200.0 * scale


def test_oracle_co_phasing_matters_with_the_upa_los():
    rates = evaluate_reference_policies(make_federation(1, seed=0, los="upa"), episodes=3, seed=0)
    # equal phases are far from optimal under planar-array LoS; the phase gradient is not
    assert rates["csi-oracle"][0] > 10.0 * rates["aligned-hover"][0]


def test_evaluate_validation():
    fed = make_federation(1, seed=0, horizon=2)
    per_episode = evaluate_reference_policies(fed, episodes=2, seed=0, policies=["random"], per_episode=True)
    assert list(per_episode) == ["random"] and per_episode["random"].shape == (1, 2)
    with pytest.raises(ValueError, match="episodes"):
        evaluate_reference_policies(fed, episodes=0)
    with pytest.raises(ValueError, match="seed"):
        evaluate_reference_policies(fed, seed=-2)
    with pytest.raises(ValueError, match="policies"):
        evaluate_reference_policies(fed, policies=["bogus"])
