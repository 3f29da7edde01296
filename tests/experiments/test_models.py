"""make_model: a model with a hyperparameter file's settings, as `sagin-fed train` builds it."""

from __future__ import annotations

import pytest

from sb3_fed.experiments import RunSpec, make_model
from sb3_fed.experiments.models import build_model

ENTRY = """\
SAGIN-Hotspot-v0@test:
  fedpg-ap:
    head: sigmoid  # test
    credit: factored-slot  # test
    learning_rate: 0.003  # test
    phase_logits: constant  # test
    phase_lr_scale: 50.0  # test
    flight: cartesian  # test
"""


def test_make_model_applies_the_file_env_options_included(tmp_path):
    path = tmp_path / "mine.yml"
    path.write_text(ENTRY)
    model = make_model("fedpg-ap", path, budget="test", seed=3, federation_seed=7)
    assert model.credit == "factored-slot"
    assert model.learning_rate == pytest.approx(0.003)
    assert model.policy.phase_lr_scale == pytest.approx(50.0)
    assert model.policy.phase_logits is not None
    assert model.policy.output_activation == "sigmoid"
    env = model.env.node_vec_env(0, 2)
    assert env.unwrapped.config.flight == "cartesian"  # the file's env option reaches the hotspots
    assert model.seed == 3
    # the same model as the runner's: identical initial parameters for the same spec
    spec = RunSpec.from_budget(
        "fedpg-ap",
        "test",
        output_activation="sigmoid",
        credit="factored-slot",
        learning_rate=0.003,
        phase_logits="constant",
        phase_lr_scale=50.0,
        env_kwargs={**RunSpec.from_budget("fedpg-ap", "test").env_kwargs, "flight": "cartesian"},
        seed=3,
        federation_seed=7,
    )
    twin = build_model(spec)
    for (name, a), (_, b) in zip(
        model.policy.state_dict().items(), twin.policy.state_dict().items(), strict=True
    ):
        assert a.equal(b), name


def test_make_model_without_a_file_takes_the_budget_settings():
    model = make_model("fedpg-ap", None, budget="test")
    assert model.credit == "joint" and model.policy.phase_logits is None


def test_make_model_refuses_a_file_without_the_entry_and_unknown_methods(tmp_path):
    with pytest.raises(ValueError, match=r"no entry for method 'fedpg-ap' at budget 'test'.*hparams=None"):
        make_model("fedpg-ap", "tuned-beyond-paper", budget="test")
    with pytest.raises(ValueError, match="method must be one of"):
        make_model("fedpg-xx")


@pytest.mark.parametrize("method", ["fedpg-ap", "svrpg"])
def test_lr_floor_decays_every_step_size_linearly_and_survives_save_load(tmp_path, method):
    spec = RunSpec.from_budget(
        method, "test", learning_rate=0.004, lr_floor=0.25, phase_logits="tied", phase_lr_scale=10.0
    )
    model = build_model(spec)
    assert model.lr_schedule(1.0) == pytest.approx(0.004) and model.lr_schedule(0.0) == pytest.approx(1e-3)
    assert model.lr_schedule(0.5) == pytest.approx(0.0025)
    model.learn(total_traces=spec.total_traces)
    # the last epoch stepped at its progress remaining (between 0 and 1), the phase vector at 10 x that
    groups = model.policy.optimizer.param_groups
    rate = groups[0]["lr"]
    assert 1e-3 < rate < 0.004 and groups[1]["lr"] == pytest.approx(10 * rate)
    assert model._current_progress_remaining == 0.0 and model.lr_schedule(0.0) == pytest.approx(1e-3)
    model.save(tmp_path / "model.zip")
    loaded = type(model).load(tmp_path / "model.zip")
    assert loaded.lr_schedule(0.0) == pytest.approx(1e-3)
    # the default builds a float step size, as every stored run was built
    assert (
        build_model(RunSpec.from_budget(method, "test")).learning_rate
        == RunSpec.from_budget(method, "test").learning_rate
    )


def test_lr_floor_bad_values_and_local_learners_are_refused():
    for value in (0.0, 1.5, -0.1):
        with pytest.raises(ValueError, match="lr_floor"):
            RunSpec.from_budget("fedpg-ap", "test", lr_floor=value)
    with pytest.raises(ValueError, match="lr_floor"):
        RunSpec.from_budget("ppo-local", "test", lr_floor=0.5)


def test_element_lr_scale_reaches_the_policy_and_bad_values_are_refused():
    spec = RunSpec.from_budget(
        "fedpg-ap", "test", phase_logits="tied", phase_lr_scale=10.0, element_lr_scale=0.2
    )
    model = build_model(spec)
    assert model.policy.element_lr_scale == 0.2
    assert [group["lr_scale"] for group in model.policy.optimizer.param_groups] == [
        1.0,
        10.0,
        pytest.approx(2.0),
    ]
    assert RunSpec.from_dict(spec.to_dict()) == spec
    # left out of the fingerprint at 1, so the stored runs keep their hashes
    plain = RunSpec.from_budget("fedpg-ap", "test", phase_logits="tied", phase_lr_scale=10.0)
    assert "element_lr_scale" not in plain.fingerprint() and spec.config_hash() != plain.config_hash()
    for value in (0.0, 1.5):
        with pytest.raises(ValueError, match=r"element_lr_scale must be a number in \(0, 1\]"):
            RunSpec.from_budget("fedpg-ap", "test", phase_logits="tied", element_lr_scale=value)
    with pytest.raises(ValueError, match=r"element_lr_scale=0\.5 needs phase_logits='tied'"):
        RunSpec.from_budget("fedpg-ap", "test", element_lr_scale=0.5)
    with pytest.raises(ValueError, match="element_lr_scale"):
        RunSpec.from_budget("ppo-local", "test", element_lr_scale=0.5)
