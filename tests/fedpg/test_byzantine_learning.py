"""Byzantine-robust FedPG learns CartPole in FedPG-BR's setting (slow tier).

FedPG-BR's CartPole setting (Fan et al., NeurIPS 2021, Sec. 5): 10 nodes, policy 16-16 ReLU,
Adam lr 1e-3, B ~ U{12..20}, b = 4, gamma 0.999, its inner loop (M ~ Geom, mean 1 + B / b).
Traces per node are counted as FedPG-BR counts them, all traces / (N + 1). The greedy return is
the mean over 10 fresh seeded episodes of the global policy acting deterministically.

Measured with these very functions (seed 0, ``OMP_NUM_THREADS=1``, the project's 2-core machine
shared with other jobs; greedy return after the budget, evaluation seed 12345):

- no faults, 300 traces per node (``NO_FAULT_MEASURED``): 157.7 (sign_guard) to 288.9 (krum); the
  untrained policy scores 9-30 (random pushes end an episode in about 9-25 steps);
- 3 of 10 sign flipping (-2.5 mu_n), 500 traces per node: the mean 9.5 (the policy that always
  pushes one way), ``fedpg_br`` 343.5, ``centered_clip`` 452.6. 40-85 s per run.

Tolerances: the thresholds sit near half the lowest measured value (100 of 200.5 for the rules of
the CartPole grid, 157.7 for SignGuard, added later; 200 of 343.5) and
at 3 times a collapsed policy's return (30), so a rule that stops learning fails, while float
differences across machines (runs drift once their float32 sums differ) have room.
"""

from __future__ import annotations

import pytest
import torch as th
from torch import nn

from sb3_fed import FedPG
from sb3_fed.aggregation import AGGREGATIONS
from sb3_fed.experiments.training import greedy_return

pytestmark = pytest.mark.slow

N_NODES = 10
#: every rule of the package but the mean
ROBUST_RULES = tuple(rule for rule in AGGREGATIONS if rule != "mean")
#: greedy return after 300 traces per node, no faults, seed 0 (measured, see the module docstring)
NO_FAULT_MEASURED = {
    "fedpg_br": 217.6,
    "multi_krum": 213.0,
    "krum": 288.9,
    "median": 200.5,
    "trimmed_mean": 222.0,
    "geometric_median": 221.8,
    "centered_clip": 221.8,
    "bucketing": 206.2,
    "history_krum": 224.3,
    "sign_guard": 157.7,
}
#: what "learns" means at 300 traces per node: the untrained policy scores 9-30
NO_FAULT_THRESHOLD = 100.0
#: greedy return after 500 traces per node, 3 of 10 sign flipping, seed 0
SIGN_FLIP_MEASURED = {"mean": 9.5, "fedpg_br": 343.5, "centered_clip": 452.6}
SIGN_FLIP_PASS = 200.0
SIGN_FLIP_FAIL = 30.0


def _cartpole(aggregation: str, faults: dict[int, str] | None = None, seed: int = 0) -> FedPG:
    return FedPG(
        "MlpPolicy",
        "CartPole-v1",
        n_nodes=N_NODES,
        personalization="none",
        e0=0,
        local_batch=(12, 20),
        master_batch=4,
        learning_rate=1e-3,
        gamma=0.999,
        inner_loop="fedpg_br",
        aggregation=aggregation,
        faults=faults,
        policy_kwargs=dict(net_arch=[16, 16], activation_fn=nn.ReLU),
        seed=seed,
        device="cpu",
    )


def _train(model: FedPG, traces_per_node: int) -> float:
    th.set_num_threads(1)
    model.learn(total_traces=traces_per_node * (N_NODES + 1))
    return greedy_return(model, "CartPole-v1", 10, seed=12345)


@pytest.mark.parametrize("rule", ROBUST_RULES)
def test_every_robust_rule_learns_cartpole_without_faults(rule):
    score = _train(_cartpole(rule), 300)
    assert score >= NO_FAULT_THRESHOLD, f"{rule}: greedy return {score:.1f} after 300 traces per node"


def test_sign_flipping_breaks_the_mean_not_fedpg_br():
    flips = {node: "sign_flip" for node in (0, 1, 2)}
    mean = _train(_cartpole("mean", flips), 500)
    robust = _train(_cartpole("fedpg_br", flips), 500)
    assert mean <= SIGN_FLIP_FAIL, f"mean: greedy return {mean:.1f} with 3 of 10 sign flipping"
    assert robust >= SIGN_FLIP_PASS, f"fedpg_br: greedy return {robust:.1f} with 3 of 10 sign flipping"


def test_centered_clipping_learns_under_sign_flipping():
    flips = {node: "sign_flip" for node in (0, 1, 2)}
    clipped = _train(_cartpole("centered_clip", flips), 500)
    assert clipped >= SIGN_FLIP_PASS, f"centered_clip: greedy return {clipped:.1f} with 3 of 10 sign flipping"


def test_every_robust_rule_has_a_measured_no_fault_return():
    assert set(NO_FAULT_MEASURED) == set(ROBUST_RULES)
