"""The study's pruner: whole seeds only, a share of the best trial's mean over the same seeds."""

from __future__ import annotations

import pytest

optuna = pytest.importorskip("optuna")

from optuna.distributions import FloatDistribution  # noqa: E402
from optuna.trial import TrialState, create_trial  # noqa: E402

from sb3_fed.experiments.pruning import ShareOfBestPruner, share_of_best  # noqa: E402


def test_share_of_best_by_hand():
    # the best over the first seed is 771, half of it 385.5
    others = [[771.0, 258.0, 43.0], [544.0, 389.0, 524.0]]
    assert share_of_best([380.0], others, 0.5)
    assert not share_of_best([390.0], others, 0.5)
    # over two seeds the best mean is max(514.5, 466.5) = 514.5; half of it 257.25
    assert share_of_best([300.0, 210.0], others, 0.5)  # mean 255
    assert not share_of_best([300.0, 220.0], others, 0.5)  # mean 260
    # a finished trial with fewer seeds than the judged one is not compared; none left: keep
    assert not share_of_best([1.0, 1.0], [[900.0]], 0.5)
    assert not share_of_best([], others, 0.5)
    # share 1: anything below the best mean over the same seeds
    assert share_of_best([770.0], others, 1.0) and not share_of_best([771.0], others, 1.0)


def _study(rates: list[list[float]], state: TrialState = TrialState.COMPLETE):
    study = optuna.create_study(direction="maximize", pruner=ShareOfBestPruner(_rates, 0.5, 2))
    for values in rates:
        study.add_trial(
            create_trial(
                state=state,
                value=sum(values) / len(values) if state == TrialState.COMPLETE else None,
                params={"x": 0.5},
                distributions={"x": FloatDistribution(0, 1)},
                user_attrs={"seed_rates": values},
            )
        )
    return study


def _rates(trial) -> list[float]:
    return list(trial.user_attrs.get("seed_rates", []))


def test_the_pruner_waits_for_the_startup_trials_and_judges_seeds_only():
    study = _study([[800.0, 600.0, 700.0]])  # 1 complete trial, 2 needed
    trial = study.ask()
    trial.set_user_attr("seed_rates", [10.0])
    assert not trial.should_prune()  # startup: too few complete trials
    study.add_trial(
        create_trial(
            state=TrialState.COMPLETE,
            value=300.0,
            params={"x": 0.1},
            distributions={"x": FloatDistribution(0, 1)},
            user_attrs={"seed_rates": [300.0, 300.0, 300.0]},
        )
    )
    assert trial.should_prune()  # 10 < 0.5 x 800
    trial.set_user_attr("seed_rates", [400.0])
    assert not trial.should_prune()  # 400 = 0.5 x 800: not below
    trial.set_user_attr("seed_rates", [400.0, 290.0])
    assert trial.should_prune()  # 345 < 0.5 x 700
    other = study.ask()
    assert not other.should_prune()  # no seed finished: nothing to judge (the periodic curve never prunes)
    other.report(0.0, step=0)
    assert not other.should_prune()


def test_pruned_trials_count_as_comparisons_but_not_as_startup():
    study = _study([[900.0]], state=TrialState.PRUNED)
    trial = study.ask()
    trial.set_user_attr("seed_rates", [100.0])
    assert not trial.should_prune()  # no complete trial yet
    study = _study([[200.0, 200.0, 200.0], [210.0, 200.0, 190.0]])
    study.add_trial(
        create_trial(
            state=TrialState.PRUNED,
            params={"x": 0.5},
            distributions={"x": FloatDistribution(0, 1)},
            user_attrs={"seed_rates": [900.0]},
            intermediate_values={0: 1.0},
        )
    )
    trial = study.ask()
    trial.set_user_attr("seed_rates", [300.0])
    assert trial.should_prune()  # 300 < 0.5 x 900, the pruned trial's first seed


@pytest.mark.parametrize("share", [0.0, -0.1, 1.5, float("nan"), "half"])
def test_bad_share_is_refused(share):
    with pytest.raises(ValueError, match=r"prune_share must be a number in \(0, 1\]"):
        ShareOfBestPruner(_rates, share)
