"""`sagin-fed train/run --hparams/--head/--credit`: which settings a run gets."""

from __future__ import annotations

import pytest

from sb3_fed import cli
from sb3_fed.experiments import hparams as hp
from sb3_fed.experiments.grid import RunSpec


def _spec(*flags: str) -> RunSpec:
    args = cli.build_parser().parse_args(["train", *flags])
    return cli._train_spec(args)


def test_train_defaults_to_the_tuned_file_at_the_paper_budget():
    spec = _spec()
    tuned = hp.settings_for(hp.load("tuned"), "paper")["fedpg-ap"]
    assert (spec.output_activation, spec.credit) == ("sigmoid", "joint")
    assert (spec.learning_rate, spec.gamma, spec.iw_clip) == (tuned["learning_rate"], 0.995, None)
    factored = _spec("--credit", "factored")
    assert (factored.output_activation, factored.credit) == ("sigmoid", "factored")
    assert factored.local_learning_rate == pytest.approx(0.048706, rel=1e-4)


def test_untuned_is_the_stored_grid():
    spec = _spec("--hparams", "untuned")
    assert spec.config_hash() == RunSpec.from_budget("fedpg-ap", "paper", experiment="train").config_hash()
    assert spec.output_activation is None and spec.learning_rate == 1e-3


def test_flags_override_the_file():
    spec = _spec("--head", "linear", "--learning-rate", "0.003")
    assert (spec.output_activation, spec.learning_rate) == (None, 0.003)


def test_quick_budget_has_no_tuned_entry():
    spec = _spec("--budget", "quick")
    assert spec.config_hash() == RunSpec.from_budget("fedpg-ap", "quick", experiment="train").config_hash()


def test_credit_on_a_local_learner_is_refused(capsys):
    assert cli.main(["train", "--method", "ppo-local", "--budget", "test", "--credit", "factored"]) == 2
    assert "apply to the native GPOMDP methods only" in capsys.readouterr().err


def test_bad_hparams_file_is_a_usage_error(tmp_path, capsys):
    path = tmp_path / "bad.yml"
    path.write_text("SAGIN-Hotspot-v0@test:\n  fedpg-ap:\n    gamma: 1.5\n")
    assert cli.main(["train", "--budget", "test", "--hparams", str(path), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "gamma must be a number in (0, 1]" in err and str(path) in err


@pytest.mark.parametrize("command", ["train", "run", "tune"])
def test_help_lists_the_flags(command, capsys):
    with pytest.raises(SystemExit):
        cli.main([command, "--help"])
    out = capsys.readouterr().out
    assert "--head" in out and "--credit" in out


def test_tune_flags_fix_the_studys_options():
    flags = "--method fedpg-ap --budget test --head linear --credit factored-slot --flight cartesian"
    flags += " --observation relative --offset-scale 50 --phase-logits tied --element-lr-scale 0.1"
    args = cli.build_parser().parse_args(
        ["tune", *flags.split(), "--lr-floor", "0.5", "--seeds", "100", "101"]
    )
    config = cli._tune_config(args)
    assert (config.offset_scale, config.element_lr_scale, config.lr_floor) == (50.0, 0.1, 0.5)
    assert (
        config.name
        == "fedpg-ap-linear-factored-slot-cartesian-relative-offset50-tied-element0.1-floor0.5-test"
    )
    assert config.seeds == (100, 101)
    assert (config.los, config.handover) == ("ones", "paper")
    upa = cli.build_parser().parse_args(["tune", *flags.split(), "--los", "upa", "--handover", "elevation"])
    assert "-offset50-upa-elevation-tied-" in cli._tune_config(upa).name
    bad = cli.build_parser().parse_args(["tune", "--method", "fedpg-ap", "--element-lr-scale", "0.1"])
    with pytest.raises(ValueError, match=r"element_lr_scale=0\.1 needs phase_logits='tied'"):
        cli._tune_config(bad)
