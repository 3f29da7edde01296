"""The sagin-fed command, run in-process through main() (the module is named apart from tests/envs/test_cli.py)."""

from __future__ import annotations

import json
import shutil
import sys

import pytest
from PIL import Image

from sb3_fed import cli
from sb3_fed.cli import main
from sb3_fed.experiments import runner
from sb3_fed.experiments.figures import FIGURES
from sb3_fed.experiments.grid import EXPERIMENTS


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """One FedPG-AP run of the test budget, trained through `sagin-fed train`."""
    out = tmp_path_factory.mktemp("train")
    assert (
        main(["train", "--budget", "test", "--method", "fedpg-ap", "--traces", "40", "--out", str(out)]) == 0
    )
    return out / "train" / "fedpg-ap_seed0"


@pytest.mark.parametrize(
    "command", ["train", "run", "plot", "evaluate", "decompose", "render", "demo", "list"]
)
def test_help_explains_each_command(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command, "--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    assert f"sagin-fed {command}" in text
    if command == "run":
        assert all(name in text for name in EXPERIMENTS) and "--workers" in text and "relative" in text
    if command == "plot":
        assert all(name in text for name in FIGURES)


def test_top_level_help_lists_the_commands(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    for command in ("train", "run", "plot", "evaluate", "render", "demo"):
        assert command in text


@pytest.mark.parametrize(
    ("argv", "valid"),
    [
        (["run", "fig5"], "training_comparison"),
        (["plot", "training_comparison"], "fig13"),
        (["train", "--method", "ppo"], "fedpg-ap"),
        (["run", "thresholds", "--budget", "huge"], "quick"),
    ],
)
def test_unknown_names_list_the_valid_ones(argv, valid, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice" in err and valid in err


def test_run_then_plot_then_skip(tmp_path, capsys):
    out = str(tmp_path)
    argv = ["run", "training_comparison", "--budget", "test", "--seeds", "1", "--out", out, "--no-progress"]
    assert main(argv) == 0
    assert "training_comparison: 4 trained ->" in capsys.readouterr().out
    assert main(argv) == 0
    assert "training_comparison: 4 skipped ->" in capsys.readouterr().out
    assert main(["plot", "fig5", "--results", out, "--out", str(tmp_path / "fig5.png")]) == 0
    with Image.open(tmp_path / "fig5.png") as png:
        assert png.format == "PNG"
    assert main(["plot", "all", "--results", out]) == 0  # the figures whose results exist
    captured = capsys.readouterr()
    assert (tmp_path / "figures" / "fig6.png").exists() and not (tmp_path / "figures" / "fig13.png").exists()
    assert "skipped fig13" in captured.err
    assert main(["plot", "fig13", "--results", out]) == 2
    assert "sagin-fed run validation" in capsys.readouterr().err


def test_local_learners_run_and_plot_with_relative_thresholds_by_default(tmp_path, capsys):
    """local_learners declares threshold_mode="relative": run and plot need no --threshold-mode."""
    out = str(tmp_path)
    argv = ["run", "local_learners", "--budget", "test", "--seeds", "1", "--out", out, "--no-progress"]
    assert main(argv) == 0
    assert f"local_learners: 3 trained -> {tmp_path / 'local_learners-relative'}" in capsys.readouterr().out
    manifest = json.loads((tmp_path / "local_learners-relative" / "experiment.json").read_text())
    assert manifest["threshold_mode"] == "relative" and not (tmp_path / "local_learners").exists()
    config = json.loads(
        (tmp_path / "local_learners-relative" / "ppo-local_seed0" / "config.json").read_text()
    )
    assert config["spec"]["thresholds"] == [0.9, 1.0] and config["spec"]["local_learner_n_envs"] == 4
    assert main(["plot", "local_learners", "--results", out, "--out", str(tmp_path / "ll.png")]) == 0
    assert (tmp_path / "ll.png").stat().st_size > 5_000
    # the absolute variant is still there on request
    assert main(["plot", "local_learners", "--results", out, "--threshold-mode", "absolute"]) == 2
    assert "sagin-fed run local_learners" in capsys.readouterr().err


def test_a_results_folder_of_another_config_is_refused(tmp_path, capsys):
    out = str(tmp_path)
    assert (
        main(["run", "initial_partition", "--budget", "test", "--seeds", "1", "--out", out, "--no-progress"])
        == 0
    )
    capsys.readouterr()
    argv = ["run", "initial_partition", "--budget", "quick", "--seeds", "1", "--out", out, "--no-progress"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "budget='test', this run has budget='quick'" in err and "not mixed in" in err


def test_train_from_a_json_config_and_bad_configs(tmp_path, capsys):
    config = tmp_path / "run.json"
    config.write_text(json.dumps({"method": "fedpg-fp", "budget": "test", "e0": 2, "total_traces": 30}))
    assert (
        main(["train", "--config", str(config), "--seed", "4", "--out", str(tmp_path), "--no-progress"]) == 0
    )
    stored = runner.read_run_config(tmp_path / "train" / "fedpg-fp_seed4")
    assert (stored.method, stored.e0, stored.seed, stored.total_traces) == ("fedpg-fp", 2, 4, 30)
    config.write_text(json.dumps({"method": "svrpg", "bogus": 1}))
    assert main(["train", "--config", str(config), "--out", str(tmp_path)]) == 2
    assert "valid settings: method, seed" in capsys.readouterr().err
    config.write_text(json.dumps({"budget": "test", "env_kwargs": {"n_users": 0}}))
    assert main(["train", "--config", str(config), "--out", str(tmp_path)]) == 2
    assert "n_users" in capsys.readouterr().err


def test_yaml_config_needs_pyyaml_or_works(tmp_path, monkeypatch, capsys):
    config = tmp_path / "run.yaml"
    config.write_text("method: fedpg-np\nbudget: test\ntotal_traces: 20\n")
    monkeypatch.setitem(sys.modules, "yaml", None)  # as if pyyaml were not installed
    assert main(["train", "--config", str(config), "--out", str(tmp_path)]) == 2
    assert "needs pyyaml" in capsys.readouterr().err
    monkeypatch.undo()
    pytest.importorskip("yaml")
    assert main(["train", "--config", str(config), "--out", str(tmp_path), "--no-progress"]) == 0


def test_evaluate_a_run(trained, tmp_path, capsys):
    capsys.readouterr()
    report = tmp_path / "eval.json"
    assert main(["evaluate", str(trained), "--runs", "4", "--references", "--json", str(report)]) == 0
    out = capsys.readouterr().out
    assert "| fedpg-ap | all |" in out and "| csi-oracle | node_2 |" in out
    data = json.loads(report.read_text())
    assert set(data["results"]) == {"fedpg-ap", "random", "aligned-hover", "csi-oracle"}
    assert data["results"]["fedpg-ap"]["all"]["n_runs"] == 3 * 4


def test_decompose_a_run(trained, tmp_path, capsys):
    capsys.readouterr()
    report = tmp_path / "decompose.json"
    assert main(["decompose", str(trained), "--runs", "3", "--seed", "7", "--json", str(report)]) == 0
    out = capsys.readouterr().out
    assert (
        "| node | learned | learned flight, equal phases | aligned flight, learned phases | aligned-hover |"
        in out
    )
    assert "| mean |" in out
    data = json.loads(report.read_text())
    assert (data["runs"], data["seed"], len(data["nodes"])) == (3, 7, 3)
    node = data["nodes"][0]
    assert 0.0 <= node["phase_coherence"] <= 1.0 and node["aligned-hover"] > 0
    assert 0.0 <= node["phase_spread"] <= 1.0 and node["flight_spread"] >= 0.0
    assert len(data["distance_m"][0]["learned"]) == len(data["distance_m"][0]["aligned-hover"])
    with pytest.raises(SystemExit) as exit_:  # argparse: a spread needs 2 runs
        main(["decompose", str(trained), "--runs", "1"])
    assert exit_.value.code == 2
    assert "expected an integer >= 2, got 1" in capsys.readouterr().err


def test_a_run_folder_without_its_model_says_why(trained, tmp_path, capsys):
    """Committed results hold no models: evaluate says so instead of a bare 'not found'."""
    bare = tmp_path / "bare"
    bare.mkdir()
    for name in ("config.json", "metrics.csv", "DONE"):
        shutil.copy(trained / name, bare / name)
    capsys.readouterr()
    assert main(["evaluate", str(bare), "--runs", "2"]) == 2
    err = capsys.readouterr().err
    assert "has no model.zip" in err and "models are not stored with committed results" in err
    assert "sagin-fed train" in err  # a `train` run belongs to no experiment of the grid


def test_render_a_node(trained, tmp_path, capsys):
    gif = tmp_path / "node1.gif"
    assert main(["render", str(trained / "model.zip"), "--gif", str(gif), "--node", "1", "--seed", "3"]) == 0
    with Image.open(gif) as image:
        assert image.format == "GIF" and image.n_frames == 1 + 5  # the initial state and T = 5 slots
    assert "node 1" in capsys.readouterr().out
    assert main(["render", str(trained), "--gif", str(gif), "--node", "7"]) == 2
    assert "--node must be in [0, 2]" in capsys.readouterr().err
    assert main(["render", str(tmp_path / "nothing.zip"), "--gif", str(gif)]) == 2


def test_demo_calls_run_demo(tmp_path, monkeypatch):
    import sb3_fed.demo

    calls = []
    monkeypatch.setattr(sb3_fed.demo, "run_demo", lambda out, **kwargs: calls.append((out, kwargs)))
    argv = ["demo", "--out", str(tmp_path), "--traces", "50", "--net-arch", "8", "8", "--env", "n_users=4"]
    assert main(argv) == 0
    out, kwargs = calls[0]
    assert out == str(tmp_path) and kwargs["traces"] == 50 and kwargs["net_arch"] == (8, 8)
    assert kwargs["env_kwargs"] == {"n_users": 4}


def test_env_pairs_parse_json_values():
    assert cli._env_pair("n_users=5") == ("n_users", 5)
    assert cli._env_pair("link-budget=physical") == ("link_budget", "physical")
    assert cli._env_pair("ports=[3, 3]") == ("ports", [3, 3])


def test_run_only_the_groups_named(tmp_path, capsys):
    out = str(tmp_path)
    argv = ["run", "initial_partition", "--budget", "test", "--seeds", "1", "--out", out, "--no-progress"]
    assert main([*argv, "--groups", "e0-2", "e0-0"]) == 0
    assert "initial_partition: 2 trained ->" in capsys.readouterr().out
    assert sorted(p.name for p in (tmp_path / "initial_partition").glob("e0-*")) == [
        "e0-0_seed0",
        "e0-2_seed0",
    ]
    assert main([*argv, "--groups", "e0-9"]) == 2
    assert "pattern 'e0-9' matches no group; groups: e0-0, e0-1, e0-2" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="not of 'all'"):
        main(["run", "all", "--groups", "e0-0", "--out", out])
