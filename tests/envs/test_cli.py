"""The sagin-envs command, run in-process through main()."""

from __future__ import annotations

import json
import re

import gymnasium as gym
import pytest
from PIL import Image

from sagin_envs.__main__ import main
from sagin_envs.baselines import make_policy, rollout

RATE = re.compile(r"mean rate ([0-9.e+-]+) kbps")


def test_demo_writes_a_gif_and_a_png(tmp_path, capsys):
    # 8 slots keep the test quick (`make demo` renders the full T = 30)
    assert main(["demo", "--out", str(tmp_path), "--seed", "0", "--horizon", "8"]) == 0
    out = capsys.readouterr().out
    with Image.open(tmp_path / "episode.gif") as gif:
        assert gif.format == "GIF" and gif.n_frames == 9  # the initial state and 8 slots
    with Image.open(tmp_path / "rate.png") as png:
        assert png.format == "PNG" and png.size[0] > 300
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episode.gif", "rate.png"]
    # the printed rate is the rollout's: aligned-hover on the default hotspot, seed 0
    env = gym.make("SAGIN-Hotspot-v0", horizon=8)
    expected = rollout(env, make_policy("aligned-hover", env), seed=0)["mean_rate_kbps"]
    assert float(RATE.search(out).group(1)) == pytest.approx(expected, rel=1e-3)
    for name in ("random", "aligned-hover", "csi-oracle"):
        assert name in out


def test_demo_options(tmp_path, capsys):
    args = ["demo", "--out", str(tmp_path), "--policy", "csi-oracle", "--link-budget", "physical"]
    assert main([*args, "--horizon", "3", "--seed", "2"]) == 0
    out = capsys.readouterr().out
    assert "policy csi-oracle, link budget physical, seed 2" in out
    assert 0.0 < float(RATE.search(out).group(1)) < 0.01  # the physical preset is 60 dB down
    with Image.open(tmp_path / "episode.gif") as gif:
        assert gif.n_frames == 4


def test_reference_table_prints_markdown_and_json(capsys):
    assert main(["reference-table", "--episodes", "2", "--n-hotspots", "2", "--horizon", "5"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    table = [line for line in lines if line.startswith("|")]
    assert table[0] == "| policy | paper (kbps) | physical (kbps) |"
    assert [row.split("|")[1].strip() for row in table[2:]] == ["random", "aligned-hover", "csi-oracle"]
    assert all("±" in row for row in table[2:])
    numbers = json.loads(lines[-1])
    assert numbers["unit"] == "kbps" and numbers["episodes"] == 2 and numbers["n_hotspots"] == 2
    for budget in ("paper", "physical"):
        assert set(numbers[budget]) == {"random", "aligned-hover", "csi-oracle"}
        assert len(numbers[budget]["csi-oracle"]["per_hotspot"]) == 2
    paper = numbers["paper"]
    assert paper["csi-oracle"]["mean"] > paper["aligned-hover"]["mean"] > paper["random"]["mean"]


def test_rollout_prints_each_episode(capsys):
    argv = ["rollout", "--policy", "aligned-hover", "--episodes", "3", "--seed", "4", "--n-users", "4"]
    assert main(argv) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [line.split(":")[0] for line in lines[:3]] == [f"episode {i} (seed {4 + i})" for i in range(3)]
    env = gym.make("SAGIN-Hotspot-v0", n_users=4)
    expected = rollout(env, make_policy("aligned-hover", env), seed=5)["mean_rate_kbps"]
    assert float(RATE.search(lines[1]).group(1)) == pytest.approx(expected, rel=1e-3)
    assert lines[3].startswith("aligned-hover:") and "over 3 episodes" in lines[3]


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["rollout", "--policy", "greedy"], "choose from 'random', 'aligned-hover', 'csi-oracle'"),
        (["demo", "--policy", "nope"], "choose from 'random', 'aligned-hover', 'csi-oracle'"),
        (["demo", "--link-budget", "optimistic"], "choose from 'physical', 'paper'"),
        (["rollout", "--policy", "random", "--n-users", "0"], "n_users must be a positive integer"),
        (["rollout", "--policy", "random", "--episodes", "0"], "--episodes: expected an integer >= 1"),
        (["reference-table", "--seed", "-1"], "--seed: expected an integer >= 0"),
        (["fly"], "choose from 'demo', 'reference-table', 'rollout'"),
        ([], "required: COMMAND"),
    ],
)
def test_errors_name_the_valid_choices(argv, expected, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    assert expected in capsys.readouterr().err


def test_help_describes_every_command(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for command in ("demo", "reference-table", "rollout"):
        assert command in out
    with pytest.raises(SystemExit):
        main(["rollout", "--help"])
    out = capsys.readouterr().out
    assert "--n-users" in out and "--link-budget {physical,paper}" in out
