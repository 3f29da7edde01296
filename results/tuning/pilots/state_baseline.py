"""Pilot: the flight's reward-to-go with a state-dependent baseline, fitted per node by least squares.

With ``credit: factored-slot`` the flight's log-likelihood at slot t is weighted by its reward-to-go
R[i, t] with the batch's per-slot mean removed and the per-slot std divided out. That baseline
ignores the state: how far the UAV is from its users, and which users are active, move R[i, t]
far more than one move does, so most of the weights' spread is noise for the flight's gradient.
Here R[i, t] first loses a linear-feature baseline b(s, t) = phi(s, t) . w, with phi = (s, s^2,
t/T, (t/T)^2, (t/T)^3, 1) (rllab's LinearFeatureBaseline, Duan et al., 2016), then takes the same
per-slot centring and scale. MODE ``prev`` (default) predicts with the weights fitted on the node's
previous batch and refits after (rllab's order: the baseline does not depend on the batch it
centres, so the estimator keeps its expectation); ``same`` fits on the batch itself. Only the
nodes' local round is patched (the master's correction keeps the per-slot baseline). Trains
tuned-beyond-paper's FedPG-AP (offsets on 100 m) on tuning federation and seed SEED for 30,000
traces, validates every node on 10 fresh environments (seed 3,000,017), as the studies do, and
prints a JSON line (in ``state_baseline.jsonl``). Not part of the package.

Usage (from the repository root, about 4 minutes on one core)::

    python results/tuning/pilots/state_baseline.py SEED [MODE]
"""

import sys
import time

import torch as th
from pilot_run import build, report

from sb3_fed import gpomdp
from sb3_fed.credit import DYNAMIC, FactoredCredit, slot_baselined_rewards
from sb3_fed.estimators import reward_to_go
from sb3_fed.stacked import TraceGrid

seed = int(sys.argv[1])
mode = sys.argv[2] if len(sys.argv) > 2 else "prev"
assert mode in ("prev", "same")
fitted: dict[int, th.Tensor] = {}


def features(obs: th.Tensor) -> th.Tensor:
    """(B, T, D) observations -> (B, T, 2 D + 4) features."""
    n_traces, horizon = obs.shape[:2]
    obs = obs.double().clamp(-10, 10)
    time_ = (th.arange(horizon, dtype=th.float64) / horizon).expand(n_traces, horizon)[..., None]
    return th.cat([obs, obs**2, time_, time_**2, time_**3, th.ones_like(time_)], dim=-1)


def fit(phi: th.Tensor, target: th.Tensor, mask: th.Tensor) -> th.Tensor:
    x, y = phi[mask], target[mask].double()
    gram = x.T @ x
    reg = 1e-5
    for _ in range(6):  # rllab's rule: more ridge until the solve is finite
        w = th.linalg.solve(gram + reg * th.eye(gram.shape[0], dtype=gram.dtype), x.T @ y)
        if th.isfinite(w).all():
            return w
        reg *= 10
    return th.zeros(phi.shape[-1], dtype=th.float64)


def flight_weights(node: int, obs, rewards, mask, gamma, eps):
    ret = reward_to_go(rewards, mask, gamma)
    phi = features(obs)
    if mode == "same":
        fitted[node] = fit(phi, ret, mask)
    w = fitted.get(node)
    residual = ret if w is None else ret - (phi @ w).to(ret.dtype)
    if mode == "prev":
        fitted[node] = fit(phi, ret, mask)
    return slot_baselined_rewards(residual * mask, mask, eps)


plain_batched = gpomdp.GPOMDPEstimator._batched_gradients


class CapturedGrid(TraceGrid):
    """The local round's grid, kept so that the credit's weights can read its observations."""

    last: TraceGrid | None = None

    @classmethod
    def from_traces(cls, traces, n_steps=None):
        CapturedGrid.last = TraceGrid.from_traces(traces, n_steps=n_steps)
        return CapturedGrid.last


def batched_gradients(self, tasks, epoch):
    # the package's round, with the credit's weights wrapped for its duration: the node whose
    # rewards they get (a view of the grid's row n) takes the state baseline on its flight row
    assert isinstance(self.credit, FactoredCredit)
    dyn = self.credit.kinds.index(DYNAMIC)
    plain_weights = self.credit.weights

    def weights(rewards, mask, gamma, normalize=True, eps=1e-8, discount_weighting=False):
        w = plain_weights(rewards, mask, gamma, normalize, eps, discount_weighting)
        grid = CapturedGrid.last
        rows = [n for n in range(len(tasks)) if grid.rewards[n].data_ptr() == rewards.data_ptr()]
        if len(rows) != 1:
            return w
        n = rows[0]
        w = w.clone()
        w[dyn] = flight_weights(tasks[n].node, grid.observations[n], rewards, mask, gamma, eps).to(w.dtype)
        return w

    self.credit.weights = weights
    try:
        return plain_batched(self, tasks, epoch)
    finally:
        del self.credit.weights


gpomdp.TraceGrid = CapturedGrid
gpomdp.GPOMDPEstimator._batched_gradients = batched_gradients
fed, model = build(seed)
t = time.time()
model.learn(total_traces=30_000)
report(model, fed, {"seed": seed, "baseline": f"linear-{mode}"}, {"s": time.time() - t})
