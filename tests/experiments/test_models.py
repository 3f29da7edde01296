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
