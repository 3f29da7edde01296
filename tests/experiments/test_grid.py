"""Experiment declarations (sb3_fed.experiments.grid): the paper's grid, budgets, validated RunSpecs."""

from __future__ import annotations

import dataclasses
import math

import pytest

from sb3_fed.experiments import grid
from sb3_fed.experiments.grid import (
    BUDGETS,
    EXPERIMENTS,
    METHODS,
    PAPER_THRESHOLD_PAIRS,
    RELATIVE_THRESHOLDS,
    RunSpec,
    buffer_area,
    get_budget,
    get_experiment,
)


def test_the_paper_experiments_are_declared():
    assert list(EXPERIMENTS) == [
        "training_comparison",
        "thresholds",
        "initial_partition",
        "validation",
        "local_learners",
        "system_model",
        "byzantine",
    ]
    comparison = EXPERIMENTS["training_comparison"]
    assert [g.method for g in comparison.groups] == ["fedpg-ap", "fedpg-np", "fedpg-fp", "svrpg"]
    assert all(g.thresholds == (2.5, 3.0) and g.e0 == 1 for g in comparison.groups)  # paper Sec. V.B
    assert comparison.figures == ("Fig. 5", "Fig. 6", "Fig. 7", "Fig. 8")
    thresholds = EXPERIMENTS["thresholds"]
    assert [g.thresholds for g in thresholds.groups] == [
        (2.0, 2.5),
        (2.0, 3.0),
        (2.5, 3.0),
        (2.5, 3.5),
        (3.0, 3.5),
    ]
    assert "Table II" in thresholds.figures and all(g.e0 == 1 for g in thresholds.groups)
    partition = EXPERIMENTS["initial_partition"]
    assert [g.e0 for g in partition.groups] == [0, 1, 2] and all(
        g.thresholds == (2.5, 3.0) for g in partition.groups
    )
    assert (
        EXPERIMENTS["validation"].kind == "validation"
        and EXPERIMENTS["validation"].source == "training_comparison"
    )
    assert EXPERIMENTS["system_model"].kind == "system" and EXPERIMENTS["system_model"].figures == (
        "Fig. 2",
        "Fig. 3",
    )
    assert {g.method for g in EXPERIMENTS["local_learners"].groups} == {"fedpg-ap", "ppo-local", "a2c-local"}
    assert set(METHODS) == {"fedpg-ap", "fedpg-np", "fedpg-fp", "svrpg", "ppo-local", "a2c-local"}


def test_table_ii_buffer_areas():
    areas = [buffer_area(pair) / math.pi for pair in PAPER_THRESHOLD_PAIRS]
    assert areas == pytest.approx([2.25, 5.00, 2.75, 6.00, 3.25])  # paper Table II


def test_relative_thresholds_keep_the_order_of_the_buffer_areas():
    assert RELATIVE_THRESHOLDS[(2.5, 3.0)] == (0.9, 1.0)
    for pair, relative in RELATIVE_THRESHOLDS.items():
        assert relative == pytest.approx((0.9 + 0.2 * (pair[0] - 2.5), 0.9 + 0.2 * (pair[1] - 2.5)))
    absolute = [buffer_area(p) for p in PAPER_THRESHOLD_PAIRS]
    relative = [buffer_area(RELATIVE_THRESHOLDS[p]) for p in PAPER_THRESHOLD_PAIRS]
    assert sorted(range(5), key=absolute.__getitem__) == sorted(range(5), key=relative.__getitem__)
    specs = EXPERIMENTS["thresholds"].runs("test", 1, threshold_mode="relative")
    assert [s.thresholds for s in specs] == [RELATIVE_THRESHOLDS[p] for p in PAPER_THRESHOLD_PAIRS]
    assert all(s.threshold_mode == "relative" for s in specs)
    assert specs[2].label == "(0.9, 1)" and specs[2].group == "t2.5-3.0"
    assert EXPERIMENTS["thresholds"].folder("relative") == "thresholds-relative"
    assert EXPERIMENTS["thresholds"].folder() == "thresholds"


def test_paper_budget_is_the_papers_setting():
    paper = BUDGETS["paper"]
    assert (paper.total_traces, paper.n_seeds, paper.n_hotspots) == (30_000, 5, 5)
    assert paper.net_arch == (1024, 512, 256) and paper.local_batch == (60, 70) and paper.master_batch == 32
    assert paper.env_kwargs == {} and paper.eval_runs == 100
    assert (paper.early_traces, paper.final_traces) == (8_000, 10_000)
    spec = EXPERIMENTS["training_comparison"].runs("paper")[0]
    assert spec.thresholds == (2.5, 3.0) and spec.threshold_mode == "absolute" and spec.e0 == 1


def test_windows_scale_with_the_budget():
    quick = BUDGETS["quick"]
    assert quick.early_traces == round(quick.total_traces * 8 / 30)
    assert quick.final_traces == round(quick.total_traces / 3)
    assert quick.n_seeds == 2 and quick.net_arch == (64, 64, 64) and quick.local_batch == (8, 10)


def test_runs_are_groups_times_seeds_with_unique_ids():
    for experiment in EXPERIMENTS.values():
        specs = experiment.runs("quick")
        quick = BUDGETS["quick"]
        expected = sum(g.n_seeds(quick, experiment.name == "byzantine") for g in experiment.groups)
        # byzantine: 40 CartPole groups x 2 seeds (its quick seeds) + 46 SAGIN groups x 5
        assert expected == (len(experiment.groups) * quick.n_seeds if experiment.name != "byzantine" else 310)
        assert len(specs) == expected
        assert len({s.run_id for s in specs}) == len(specs)
    specs = EXPERIMENTS["initial_partition"].runs("test", [3, 7])
    assert [s.run_id for s in specs] == [f"e0-{e}_seed{s}" for e in (0, 1, 2) for s in (3, 7)]
    assert all(s.budget == "test" and s.experiment == "initial_partition" for s in specs)


def test_config_hash_covers_what_changes_results_only():
    spec = RunSpec.from_budget("fedpg-ap", "test", seed=1)
    assert RunSpec.from_dict(spec.to_dict()) == spec
    assert RunSpec.from_dict(spec.to_dict()).config_hash() == spec.config_hash()
    assert spec.replace(label="other", checkpoint_every=7, group="g").config_hash() == spec.config_hash()
    for change in (dict(seed=2), dict(e0=2), dict(thresholds=(2.0, 3.0)), dict(env_kwargs={"n_users": 4})):
        assert spec.replace(**change).config_hash() != spec.config_hash(), change
    assert spec.fingerprint()["config_version"] == grid.CONFIG_VERSION


@pytest.mark.parametrize("budget", ["paper", "quick", "test"])
def test_local_learners_step_one_trace_per_copy_and_round(budget):
    """Budget.learner_envs copies of T steps each: B x T env steps per node and round, one whole
    trace per copy, B the budget's mean local batch."""
    b = BUDGETS[budget]
    horizon = b.env_kwargs.get("horizon", 30)
    for method in ("ppo-local", "a2c-local"):
        spec = RunSpec.from_budget(method, budget)
        assert spec.local_learner_n_envs == b.learner_envs == round(sum(b.local_batch) / 2)
        assert spec.local_learner_kwargs["n_steps"] == horizon
        assert spec.local_learner_n_envs * spec.local_learner_kwargs["n_steps"] == b.learner_steps
    assert RunSpec.from_budget("fedpg-ap", budget).local_learner_n_envs == 1


def test_local_learners_default_to_relative_thresholds():
    """Pseudo-gradients have their own scale: local_learners runs relative unless told otherwise."""
    assert {n: e.threshold_mode for n, e in EXPERIMENTS.items() if e.threshold_mode != "absolute"} == {
        "local_learners": "relative"
    }
    experiment = EXPERIMENTS["local_learners"]
    assert (
        experiment.folder() == "local_learners-relative" and experiment.folder("absolute") == "local_learners"
    )
    assert {(s.threshold_mode, s.thresholds) for s in experiment.runs("test")} == {("relative", (0.9, 1.0))}
    assert {s.thresholds for s in experiment.runs("test", threshold_mode="absolute")} == {(2.5, 3.0)}
    assert experiment.manifest("test")["threshold_mode"] == "relative"
    assert EXPERIMENTS["thresholds"].folder() == "thresholds"


def test_local_learner_n_envs_is_hashed_for_the_learners_only():
    ppo = RunSpec.from_budget("ppo-local", "test")
    assert ppo.replace(local_learner_n_envs=2).config_hash() != ppo.config_hash()
    native = RunSpec.from_budget("fedpg-ap", "test")
    assert "local_learner_n_envs" not in native.fingerprint()  # earlier native runs keep their hashes
    assert RunSpec.from_dict(
        {k: v for k, v in ppo.to_dict().items() if k != "local_learner_n_envs"}
    ) == ppo.replace(local_learner_n_envs=1)
    with pytest.raises(ValueError, match="local_learner_n_envs applies to the local-learner methods only"):
        native.replace(local_learner_n_envs=4)
    with pytest.raises(ValueError, match="local_learner_n_envs must be an integer >= 1"):
        ppo.replace(local_learner_n_envs=0)
    with pytest.raises(ValueError, match="learner_envs must be >= 1 and divide learner_steps=20, got 3"):
        dataclasses.replace(BUDGETS["test"], learner_envs=3)


def test_config_hash_changes_with_the_config_version(monkeypatch):
    spec = RunSpec.from_budget("fedpg-ap", "test")
    before = spec.config_hash()
    monkeypatch.setattr(grid, "CONFIG_VERSION", grid.CONFIG_VERSION + 1)
    assert spec.config_hash() != before


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        (dict(method="ppo"), "valid methods: fedpg-ap, fedpg-np, fedpg-fp, svrpg, ppo-local, a2c-local"),
        (dict(thresholds=(3.0, 2.5)), "sigma_close < sigma_far"),
        (dict(thresholds=(1.0,)), "pair"),
        (dict(threshold_mode="scaled"), "valid modes: absolute, relative"),
        (dict(e0=4), "e0 must be in [0, 3]"),
        (dict(seed=-1), "seed"),
        (dict(total_traces=0), "total_traces"),
        (dict(local_batch=(5, 4)), "low <= high"),
        (dict(env_kwargs={"n_user": 5}), "unknown keys ['n_user']; valid keys: n_users"),
        (dict(env_kwargs={"n_users": 0}), "n_users"),
        (dict(gamma=1.5), "gamma"),
        (dict(n_hotspots=1), "n_hotspots"),
    ],
)
def test_bad_run_settings_are_refused(changes, message):
    values = dict(method="fedpg-ap", net_arch=(8, 8, 8))
    values.update(changes)
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        RunSpec(**values)


def test_unknown_names_list_the_valid_ones():
    with pytest.raises(
        ValueError, match="unknown experiment 'fig5'; valid experiments: training_comparison, "
    ):
        get_experiment("fig5")
    with pytest.raises(ValueError, match="valid budgets: paper, quick, test"):
        get_budget("huge")
    with pytest.raises(ValueError, match="unknown run settings \\['bogus'\\]; valid settings: method, seed"):
        RunSpec.from_dict({"method": "svrpg", "bogus": 1})
    with pytest.raises(ValueError, match="valid modes"):
        EXPERIMENTS["thresholds"].runs("test", threshold_mode="bogus")
