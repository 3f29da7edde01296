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
from sb3_fed.estimators import check_finite, reward_to_go
from sb3_fed.node_sampling import sample_nodes
from sb3_fed.stacked import StackedMLP, TraceGrid, factored_loss_fn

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


def batched_gradients(self, tasks, epoch):
    policies = [task.policy for task in tasks]
    for policy in policies:
        policy.set_training_mode(False)
    if self._stacked is None or self._stacked.n_nodes != len(policies):
        self._stacked = StackedMLP(policies, precision=self.precision)
    else:
        self._stacked.load(policies)
    stacked = self._stacked
    traces, activations = sample_nodes(
        [task.vec_env for task in tasks], stacked, [task.seeds for task in tasks], self.max_episode_steps
    )
    n_traces = traces[0].n_traces
    grid = TraceGrid.from_traces(traces, n_steps=activations.n_rows // n_traces)
    assert isinstance(self.credit, FactoredCredit)
    dyn = self.credit.kinds.index(DYNAMIC)
    rows = []
    for n, task in enumerate(tasks):
        w = self.credit.weights(
            grid.rewards[n], grid.mask[n], self.gamma, self.normalize_advantage, self.advantage_eps
        ).clone()
        w[dyn] = flight_weights(
            task.node, grid.observations[n], grid.rewards[n], grid.mask[n], self.gamma, self.advantage_eps
        ).to(w.dtype)
        rows.append(w)
    weights = th.stack(rows)
    loss_fn = factored_loss_fn(stacked.action_dist, grid.actions, weights, grid.mask)
    gradients, losses = stacked.gradients(activations, loss_fn)
    for row, task in enumerate(tasks):
        check_finite(losses[row], f"node {task.node}, stage 'local loss' (epoch {epoch})")
        check_finite(gradients[row], f"node {task.node}, stage 'local gradients' (epoch {epoch})")
    return traces, gradients, [float(loss) for loss in losses]


gpomdp.GPOMDPEstimator._batched_gradients = batched_gradients
fed, model = build(seed)
t = time.time()
model.learn(total_traces=30_000)
report(model, fed, {"seed": seed, "baseline": f"linear-{mode}"}, {"s": time.time() - t})
