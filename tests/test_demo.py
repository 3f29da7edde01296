"""``make demo`` (sb3_fed.demo.run_demo) on a small env: its files, its settings, and that it learns."""

import json

import pytest

from sb3_fed.demo import DEMO_HPARAMS, PAPER_BUDGET_RATES, run_demo
from sb3_fed.experiments import hparams as hp

SMALL = dict(n_users=3, n_elements=4, phase_levels=4, horizon=5)


def test_the_demo_trains_with_the_shipped_file_and_writes_its_files(tmp_path, capsys):
    summary = run_demo(tmp_path, traces=300, net_arch=(16, 16, 16), env_kwargs=SMALL, eval_runs=2)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "demo_episode.gif",
        "demo_summary.json",
        "demo_training.png",
    ]
    assert json.loads((tmp_path / "demo_summary.json").read_text()) == summary
    # the file's env options and estimator reach the run, on top of the small env
    entry = hp.load(DEMO_HPARAMS)["SAGIN-Hotspot-v0"]["fedpg-ap"]
    assert (
        f"flight={entry['flight']}" in summary["run"]
        and f"observation={entry['observation']}" in summary["run"]
    )
    assert f"{entry['credit']} credit" in summary["run"]
    assert summary["traces"] >= 300
    rates = {name: values["mean_rate_kbps"] for name, values in summary["validation"].items()}
    # seed 0, this machine: FedPG-AP 0.343, random 0.165, aligned-hover 0.702 kbps after 345 traces;
    # the learned policy must stay clearly above random (at least 1.5x)
    assert rates["FedPG-AP"] > 1.5 * rates["random"]
    assert rates["aligned-hover"] > rates["random"]
    out = capsys.readouterr().out
    assert f"validates FedPG-AP at {PAPER_BUDGET_RATES['FedPG-AP']:g} kbps" in out


def test_the_demo_refuses_a_bad_budget(tmp_path):
    with pytest.raises(ValueError, match="traces must be a positive integer, got 0"):
        run_demo(tmp_path, traces=0)
    assert not any(tmp_path.iterdir())
