"""Hyperparameter files: the shipped ones load, validate, and `untuned` keeps the stored grid's hashes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sb3_fed.experiments import hparams as hp
from sb3_fed.experiments.grid import BUDGETS, EXPERIMENTS, METHODS, RunSpec
from sb3_fed.experiments.results import CONFIG_FILE, read_run_config

ROOT = Path(__file__).resolve().parents[2]
STORED_CONFIGS = sorted((ROOT / "results").glob(f"*/*/*/{CONFIG_FILE}"))


@pytest.mark.parametrize("name", hp.SHIPPED)
def test_shipped_files_load(name):
    data = hp.load(name)
    assert hp.ENV_ID in data
    assert set(data[hp.ENV_ID]) <= set(METHODS)


#: a run's identity: a shipped entry is its trial's run but for these (and the tuner's thresholds)
RUN_IDENTITY = ("experiment", "group", "label", "seed", "federation_seed", "threshold_mode", "thresholds")


def _stored_trial_spec(method: str, settings: dict, study: str, trial: int, group: str) -> RunSpec:
    """``settings`` as a run of ``method``, checked to be trial ``trial`` of ``study``: the study's
    best, and its seed-100 run's stored config but for the run's identity."""
    spec = RunSpec.from_budget(method, "paper", **settings)
    folder = ROOT / "results" / "tuning" / study
    assert json.loads((folder / "study.json").read_text())["best_trial"] == trial
    stored = read_run_config(folder / f"{group}_seed100")
    assert stored.replace(**{key: getattr(spec, key) for key in RUN_IDENTITY}) == spec
    return spec


def test_tuned_is_the_joint_credit_studys_best_trial():
    """`tuned` (the default of train and run): FedPG-AP's entry is trial 13 of the paper estimator's
    study, its stored run's settings; the other native methods take the same values."""
    settings = hp.settings_for(hp.load("tuned"), "paper")
    assert set(settings) == {"fedpg-ap", "fedpg-np", "fedpg-fp", "svrpg"}
    spec = _stored_trial_spec(
        "fedpg-ap", settings["fedpg-ap"], "fedpg-ap-sigmoid-joint-paper", 13, "trial0013"
    )
    assert (spec.output_activation, spec.credit, spec.iw_clip) == ("sigmoid", "joint", None)
    assert spec.learning_rate == pytest.approx(0.026889, rel=1e-4) and spec.local_learning_rate is None
    # tied steps, so SVRPG (one step size) takes FedPG-AP's entry as it is
    assert all(settings[m] == settings["fedpg-ap"] for m in ("fedpg-np", "fedpg-fp", "svrpg"))
    # the paper's estimator, not the options: the env's defaults
    assert spec.env_kwargs == {} and spec.phase_logits == "state"
    # the evaluation grid on it runs on a pinned copy
    pinned = hp.settings_for(hp.load(ROOT / "results" / "paper-tuned" / "hparams.yml"), "paper")
    assert pinned == settings
    # no entry at the quick budget: the runs keep the budget's settings
    assert hp.settings_for(hp.load("tuned"), "quick") == {}


def test_tuned_factored_is_the_factored_studys_best_trial():
    """`tuned-factored` (the default with --credit factored): FedPG-AP's entry is trial 12 of the
    factored study, separate steps; SVRPG takes the nodes' step as its one step size (a pilot on
    tuning seed 100 chose it over the master's)."""
    assert hp.default_name("factored") == "tuned-factored"
    settings = hp.settings_for(hp.load("tuned-factored"), "paper")
    study = "fedpg-ap-sigmoid-factored-paper"
    spec = _stored_trial_spec("fedpg-ap", settings["fedpg-ap"], study, 12, "trial0012")
    assert (spec.output_activation, spec.credit) == ("sigmoid", "factored")
    assert spec.local_learning_rate == pytest.approx(0.048706, rel=1e-4)
    assert all(settings[m] == settings["fedpg-ap"] for m in ("fedpg-np", "fedpg-fp"))
    ap = settings["fedpg-ap"]
    one_step = {k: v for k, v in ap.items() if k != "local_learning_rate"}
    assert settings["svrpg"] == {**one_step, "learning_rate": ap["local_learning_rate"]}
    pilot = ROOT / "results" / "tuning" / "pilots" / "svrpg-factored-step"
    chosen = read_run_config(pilot / "nodes" / "train" / "svrpg_seed100")
    assert chosen.learning_rate == settings["svrpg"]["learning_rate"] and chosen.seed == 100


@pytest.mark.parametrize("budget", list(BUDGETS))
def test_untuned_keeps_every_hash(budget):
    settings = hp.settings_for(hp.load("untuned"), budget)
    assert set(settings) == set(METHODS)
    for name, experiment in EXPERIMENTS.items():
        plain = experiment.runs(budget, [0, 1])
        untuned = experiment.runs(budget, [0, 1], settings=settings)
        assert [s.config_hash() for s in plain] == [s.config_hash() for s in untuned], name


@pytest.mark.skipif(not STORED_CONFIGS, reason="no stored results in this checkout")
def test_stored_runs_still_match_their_config():
    """Every committed run folder's config.json still reads back to its stored hash (new RunSpec
    fields at their defaults are left out of the hash), so `sagin-fed run` skips and reuses them."""
    for path in STORED_CONFIGS:
        stored = json.loads(path.read_text())
        assert read_run_config(path.parent).config_hash() == stored["config_hash"], path


def test_new_fields_change_the_hash_only_when_set():
    base = RunSpec.from_budget("fedpg-ap", "quick", experiment="training_comparison")
    assert base.config_hash() == "cfedec9cb1e6791e"  # results/quick/training_comparison/fedpg-ap_seed0
    hashes = {base.config_hash()}
    for change in (
        {"output_activation": "sigmoid"},
        {"credit": "factored"},
        {"local_learning_rate": 1e-3},
        {"iw_clip": None},
        {"adam_betas": (0.5, 0.999)},
        {"adam_eps": 1e-8},
        {"head_gain": 0.1},
        {"credit": "factored-slot"},
        {"phase_logits": "constant"},
        {"phase_logits": "constant", "phase_lr_scale": 300.0},
        {"phase_logits": "tied", "phase_lr_scale": 300.0},
        {"lr_floor": 0.1},
        {"phase_logits": "tied", "element_lr_scale": 0.1},
        {"env_kwargs": {**base.env_kwargs, "flight": "cartesian"}},
        {"env_kwargs": {**base.env_kwargs, "observation": "relative"}},
    ):
        spec = base.replace(**change)
        assert spec.config_hash() not in hashes, change
        hashes.add(spec.config_hash())
        assert RunSpec.from_dict(spec.to_dict()) == spec


def _write(tmp_path, text):
    path = tmp_path / "h.yml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("SAGIN-Hotspot-v0:\n  fedpg-ap:\n    lr: 0.01\n", "unknown key 'lr'"),
        (
            "SAGIN-Hotspot-v0:\n  fedpg-ap:\n    learning_rate: 2.0\n",
            "learning_rate must be a number in (0, 1]",
        ),
        ("SAGIN-Hotspot-v0:\n  fedpg-ap:\n    learning_rate: 1e-3\n", "got '1e-3'"),  # YAML 1.1: a string
        ("SAGIN-Hotspot-v0:\n  fedpg-ap:\n    head: tanh\n", "head must be one of linear, sigmoid"),
        (
            "SAGIN-Hotspot-v0:\n  fedpg-ap:\n    iw_clip: 0.5\n",
            "iw_clip must be a number in [1, 1e+06] or null",
        ),
        ("SAGIN-Hotspot-v0:\n  ppo-local:\n    credit: factored\n", "applies to the native methods only"),
        ("SAGIN-Hotspot-v0:\n  a2c-local:\n    clip_range: 0.2\n", "applies to ppo-local only"),
        ("SAGIN-Hotspot-v0:\n  svrpg:\n    local_learning_rate: 0.01\n", "FedPG methods only"),
        ("SAGIN-Hotspot-v0:\n  fedpg-xx:\n    gamma: 0.9\n", "unknown method 'fedpg-xx'"),
        ("SAGIN-Hotspot-v0:\n  fedpg-ap:\n    flight: spherical\n", "flight must be one of polar, cartesian"),
        (
            "SAGIN-Hotspot-v0:\n  fedpg-ap:\n    observation: raw\n",
            "observation must be one of paper, relative",
        ),
        (
            "SAGIN-Hotspot-v0:\n  fedpg-ap:\n    offset_scale: -5\n",
            "offset_scale must be a number in (0, 10000] or null",
        ),
        ("SAGIN-Hotspot-v0:\n  fedpg-ap:\n    los: ula\n", "los must be one of ones, upa"),
        (
            "SAGIN-Hotspot-v0:\n  ppo-local:\n    handover: nearest\n",
            "handover must be one of paper, elevation",
        ),
        (
            "SAGIN-Hotspot-v0:\n  fedpg-ap:\n    element_lr_scale: 2\n",
            "element_lr_scale must be a number in (0, 1]",
        ),
        (
            "SAGIN-Hotspot-v0:\n  fedpg-ap:\n    phase_lr_scale: 0\n",
            "phase_lr_scale must be a number in (0, 10000]",
        ),
        (
            "SAGIN-Hotspot-v0:\n  ppo-local:\n    element_lr_scale: 0.5\n",
            "applies to the native methods only",
        ),
        ("CartPole-v1:\n  fedpg-ap:\n    gamma: 0.9\n", "unknown env key 'CartPole-v1'"),
    ],
)
def test_bad_files_name_file_key_and_range(tmp_path, text, message):
    path = _write(tmp_path, text)
    with pytest.raises(hp.HyperparameterError) as info:
        hp.load(path)
    assert message in str(info.value)
    assert str(path) in str(info.value)


def test_missing_file_lists_the_shipped_ones():
    with pytest.raises(FileNotFoundError, match="tuned, tuned-factored, tuned-beyond-paper, untuned"):
        hp.load("no-such-file")


def test_dump_round_trips(tmp_path):
    data = {
        hp.env_key("test"): {
            "fedpg-ap": {"head": "sigmoid", "learning_rate": 0.0123, "iw_clip": None, "adam_eps": 1e-5},
            "ppo-local": {"learning_rate": 3e-4, "clip_range": 0.2},
        }
    }
    path = _write(tmp_path, hp.dump(data, {f"{hp.env_key('test')}.fedpg-ap.learning_rate": "trial 3"}))
    assert hp.load(path) == data
    assert "# trial 3" in path.read_text()


def test_learner_settings_go_to_the_learner():
    fields = hp.spec_settings({"learning_rate": 3e-4, "gamma": 0.95, "clip_range": 0.1}, "ppo-local", "test")
    spec = RunSpec.from_budget("ppo-local", "test", **fields)
    assert spec.local_learner_kwargs["learning_rate"] == 3e-4
    assert spec.local_learner_kwargs["gamma"] == 0.95
    assert spec.local_learner_kwargs["clip_range"] == 0.1
    assert spec.gamma == 0.95


def test_beyond_the_paper_options_reach_the_run():
    # flight is the env's, on top of the budget's problem size; the phase vector is the policy's
    entry = {
        "flight": "cartesian",
        "observation": "relative",
        "credit": "factored-slot",
        "phase_logits": "constant",
        "phase_lr_scale": 300,
    }
    fields = hp.spec_settings(entry, "fedpg-ap", "test")
    spec = RunSpec.from_budget("fedpg-ap", "test", **fields)
    assert spec.env_kwargs == {**BUDGETS["test"].env_kwargs, "flight": "cartesian", "observation": "relative"}
    assert (spec.credit, spec.phase_logits, spec.phase_lr_scale) == ("factored-slot", "constant", 300.0)
    from sb3_fed.experiments.models import policy_kwargs

    assert (
        policy_kwargs(spec)["phase_logits"] == "constant" and policy_kwargs(spec)["phase_lr_scale"] == 300.0
    )
    learner = RunSpec.from_budget(
        "ppo-local", "test", **hp.spec_settings({"flight": "cartesian"}, "ppo-local", "test")
    )
    assert learner.env_kwargs["flight"] == "cartesian" and "flight" not in learner.local_learner_kwargs
    with pytest.raises(
        ValueError, match=r"phase_lr_scale=300\.0 needs phase_logits in \('constant', 'tied'\)"
    ):
        RunSpec.from_budget("fedpg-ap", "test", phase_lr_scale=300.0)
    with pytest.raises(ValueError, match="phase_logits"):
        RunSpec.from_budget("fedpg-ap", "test", phase_logits="per_user")


def test_the_offset_scale_reaches_the_env():
    entry = {"flight": "cartesian", "observation": "relative", "offset_scale": 100}
    spec = RunSpec.from_budget("fedpg-ap", "test", **hp.spec_settings(entry, "fedpg-ap", "test"))
    assert spec.env_kwargs == {**BUDGETS["test"].env_kwargs, **entry}
    from sb3_fed.experiments.models import make_run_federation

    federation = make_run_federation(spec)
    assert federation.make_env(0).unwrapped.config.offset_scale == 100.0
    # a file refuses it on the paper's state, and so does the env
    with pytest.raises(hp.HyperparameterError, match="'offset_scale' needs 'observation: relative'"):
        hp.check_settings("f.yml", hp.env_key("test"), "fedpg-ap", {"offset_scale": 100})
    with pytest.raises(ValueError, match="offset_scale applies to observation='relative' only"):
        RunSpec.from_budget(
            "fedpg-ap", "test", env_kwargs={**BUDGETS["test"].env_kwargs, "offset_scale": 100}
        )


def test_the_line_of_sight_and_handover_reach_the_env():
    entry = {"los": "upa", "handover": "elevation"}
    for method in ("fedpg-ap", "ppo-local"):
        spec = RunSpec.from_budget(method, "test", **hp.spec_settings(entry, method, "test"))
        assert spec.env_kwargs == {**BUDGETS["test"].env_kwargs, **entry}
    from sb3_fed.experiments.models import make_run_federation

    config = make_run_federation(spec).make_env(0).unwrapped.config
    assert (config.los, config.handover) == ("upa", "elevation")


def test_tuned_beyond_paper_carries_the_options():
    assert hp.default_name("factored-slot") == "tuned-beyond-paper"
    settings = hp.settings_for(hp.load("tuned-beyond-paper"), "paper")
    # FedPG-AP, FedPG-NP, A2C and PPO were tuned with the options; FedPG-FP and SVRPG take FedPG-AP's
    assert set(settings) == {"fedpg-ap", "fedpg-np", "fedpg-fp", "svrpg", "a2c-local", "ppo-local"}
    assert settings["fedpg-fp"] == settings["fedpg-ap"]
    np_spec = RunSpec.from_budget("fedpg-np", "paper", **settings["fedpg-np"])
    # the study's options are FedPG-AP's; its own values (trial 19) differ, separate nodes' step
    options = ("env_kwargs", "credit", "phase_logits", "lr_floor", "output_activation")
    assert all(settings["fedpg-np"].get(k) == settings["fedpg-ap"].get(k) for k in options)
    assert np_spec.local_learning_rate == 0.033613849508107946 and np_spec.gamma == 0.9
    ap_but_nodes = {k: v for k, v in settings["fedpg-ap"].items() if k != "local_learning_rate"}
    assert settings["svrpg"] == ap_but_nodes  # SVRPG has no nodes' step
    spec = RunSpec.from_budget("fedpg-ap", "paper", **settings["fedpg-ap"])
    assert spec.env_kwargs == {"flight": "cartesian", "observation": "relative", "offset_scale": 100.0}
    assert (spec.credit, spec.phase_logits, spec.output_activation) == ("factored-slot", "tied", None)
    assert spec.lr_floor == 0.1
    assert "local_learning_rate" not in settings["fedpg-ap"]  # the study's best ties the two steps
    assert 10.0 <= spec.phase_lr_scale <= 3000.0  # the study's range
    text = (ROOT / "sb3_fed" / "hparams" / "tuned-beyond-paper.yml").read_text()
    assert "tuning seeds 100/101/102" in text  # every value says where it came from
    # the runs on the file's previous version resume on their pinned copy
    pinned = hp.settings_for(hp.load(ROOT / "results" / "paper-beyond" / "hparams.yml"), "paper")
    assert pinned["fedpg-ap"]["output_activation"] == "sigmoid"
    assert pinned["fedpg-ap"]["env_kwargs"] == {"flight": "cartesian"}
    relative = hp.settings_for(hp.load(ROOT / "results" / "paper-beyond-relative" / "hparams.yml"), "paper")
    assert relative["fedpg-ap"]["phase_logits"] == "constant" and "lr_floor" not in relative["fedpg-ap"]
    tied = hp.settings_for(hp.load(ROOT / "results" / "paper-beyond-tied" / "hparams.yml"), "paper")
    # that one with the tied vector and the decay, nothing else
    assert tied["fedpg-ap"] == {**relative["fedpg-ap"], "phase_logits": "tied", "lr_floor": 0.1}
    # the current file is that one with the offsets on 100 m, nothing else
    env = {**tied["fedpg-ap"]["env_kwargs"], "offset_scale": 100.0}
    assert settings["fedpg-ap"] == {**tied["fedpg-ap"], "env_kwargs": env}
    # pinned for the grid made on it, as each earlier version is; the version before FedPG-NP's
    # study is paper-beyond-offset's, the same but FedPG-NP on FedPG-AP's values
    # (the native methods: the learners' entries came after that grid)
    natives = {m: v for m, v in settings.items() if m not in ("a2c-local", "ppo-local")}
    assert hp.settings_for(hp.load(ROOT / "results" / "paper-beyond-np" / "hparams.yml"), "paper") == natives
    offset = hp.settings_for(hp.load(ROOT / "results" / "paper-beyond-offset" / "hparams.yml"), "paper")
    assert offset == {**settings, "fedpg-np": settings["fedpg-ap"]}
    # the grid on FedPG-AP's study's best (not shipped): its element offsets on 0.1, the others as there
    element = hp.settings_for(hp.load(ROOT / "results" / "paper-beyond-element" / "hparams.yml"), "paper")
    assert element["fedpg-ap"]["element_lr_scale"] == 0.1
    assert all(element[m] == offset[m] for m in ("fedpg-np", "fedpg-fp", "svrpg"))


def test_the_light_copies_of_the_choices_match_the_package():
    # grid.py spells these out so that describing runs imports no torch; they must not drift
    from sb3_fed.credit import CREDIT_RULES
    from sb3_fed.experiments.grid import CREDITS, PHASE_LOGITS, PHASE_VECTORS
    from sb3_fed.fedpg.policies import PHASE_LOGITS as POLICY_PHASE_LOGITS
    from sb3_fed.fedpg.policies import PHASE_VECTORS as POLICY_PHASE_VECTORS

    assert CREDITS == CREDIT_RULES
    assert PHASE_LOGITS == POLICY_PHASE_LOGITS and PHASE_VECTORS == POLICY_PHASE_VECTORS


# each learner's shipped entry: its study, the trial it is, the trial's run folders (a retried draw
# runs in the folders of the trial it retries) and that trial's step size as a spot check
LEARNER_ENTRIES = [
    ("a2c-local", "a2c-local-cartesian-relative-offset100-tied-paper", 18, "trial0018", 1.4998e-3),
    ("ppo-local", "ppo-local-cartesian-relative-offset100-tied-paper", 14, "trial0014", 1.8768e-3),
]


@pytest.mark.parametrize(("method", "study", "trial", "group", "learning_rate"), LEARNER_ENTRIES)
def test_tuned_beyond_paper_learner_entry_is_its_studys_best_trial(
    method, study, trial, group, learning_rate
):
    settings = hp.settings_for(hp.load("tuned-beyond-paper"), "paper")[method]
    spec = _stored_trial_spec(method, settings, study, trial, group)
    assert spec.local_learner_kwargs["learning_rate"] == pytest.approx(learning_rate, rel=1e-4)
    pinned = hp.settings_for(hp.load(ROOT / "results" / "paper-beyond-offset" / "hparams.yml"), "paper")
    assert pinned[method] == settings  # the local learners' grid runs on the same entry
