"""Pilots of 2026-12-20 on what holds FedPG-AP back (docs/tuning.md): not part of the package.

Each pilot trains the factored study's best trial (12) on tuning seed 101 with one change, made by
patching the package in this process only:

- ``flight-gain S``: the head's flight outputs are multiplied by S (their initial weights divided
  by S, so the start is unchanged): Adam's steps on them are S times larger;
- ``sgd LR``: plain gradient steps (``torch.optim.SGD``, the paper's "step size eta") at LR,
  master and nodes tied, instead of Adam;
- ``body-lr F``: the hidden layers' step size is F times the head's (F = 0 keeps them at their
  random initialisation);
- ``flight-slot 0``: the dynamic (flight) term is weighted by the reward-to-go with a per-slot
  batch baseline and scale, (R[i, t] - mean_i' R[i', t]) / std_i' R[i', t], instead of the
  paper's per-trajectory normalisation (an unbiased, time-dependent baseline);
- ``joint-slot 0``: the same weight for the whole action, on the joint study's best trial (13);
- ``linear 0``: trial 12's settings with the linear head;
- ``linear-cartesian 0``: the same, with the flight action read as a Cartesian step
  v_max (2 f - 1), capped at v_max, instead of (yaw, distance): the step toward the users is then
  a linear function of the observation. Aligned-hover still speaks (yaw, distance), so
  ``decompose`` is not meaningful for this variant;
- ``flight-only 0``: the env plays equal phases whatever the policy outputs and the phase term's
  weight is 0, so the whole network learns the flight alone (can the flight be learned at all
  with this credit and budget, without the phases to compete with?);
- ``local-flight-only 0``: the same, with every node training all its layers on its own traces
  (partition Z: nothing inherited from the global policy after the first epoch), so each node can
  learn its own flight;
- ``beta-mean 0``: the flight Betas parametrised by their mode mu = sigmoid(x_1) and an excess
  concentration s = softplus(x_2) (alpha = 1 + mu s, beta = 1 + (1 - mu) s) instead of
  alpha = 1 + softplus(x_1), beta = 1 + softplus(x_2), whose edges (one concentration at 1, the
  other large) are where the learned flights end;
- ``flight-only-cartesian-slot 0``: ``flight-only`` with the Cartesian flight of
  ``linear-cartesian`` and the per-slot baseline of ``flight-slot`` (sigmoid head): the flight alone
  under the most favourable of these changes;
- ``cartesian-slot 0``: the Cartesian flight and the per-slot baseline with the phases learned
  as usual (factored credit, sigmoid head);
- ``cartesian-slot-detach 0``: the same, with the phase outputs of the head reading a detached
  copy of the last hidden layer, so that only the flight trains the hidden layers;
- ``cartesian-slot-constant 0``: the same, with the phase outputs the head's phase bias alone (a
  learned vector that does not depend on the state, as SB3's ``log_std``);
- ``cartesian-slot-constant-fast S``: the same, the phase vector a parameter of its own whose
  step size is S times the others';
- ``options S``: no patch: the package's own options for the same three changes,
  ``env_kwargs={"flight": "cartesian"}``, ``credit="factored-slot"``, ``phase_logits="constant"``
  and ``phase_lr_scale=S`` (the check that the package reproduces ``cartesian-slot-constant-fast``;
  not bit for bit: the flight head is initialised as a 4-row matrix and the gradient is the
  stacked path's).

Usage (from the repository root; a run takes about 10 minutes on one core)::

    python results/tuning/pilots/pilots.py train body-lr 0 --seed 101
    python results/tuning/pilots/pilots.py decompose body-lr 0 RUN_DIR --json OUT.json
    python results/tuning/pilots/pilots.py saturation body-lr 0 RUN_DIR
    python results/tuning/pilots/pilots.py flight-beta none 0 RUN_DIR
    python results/tuning/pilots/pilots.py open-loop none 0 --seed 101

``decompose`` and ``saturation`` load the run with the same patch (its parameters or optimizer
groups differ from the package's).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from torch import nn

HERE = Path(__file__).resolve().parent
STUDY_DIR = HERE.parent / "fedpg-ap-sigmoid-factored-paper"
BEST_TRIAL = 12
JOINT_DIR = HERE.parent / "fedpg-ap-sigmoid-joint-paper"
JOINT_BEST = 13


class _ScaledFlight(nn.Module):
    """The head with its first ``k`` outputs (the Beta parameters) multiplied by ``gain``."""

    def __init__(self, linear: nn.Linear, k: int, gain: float) -> None:
        super().__init__()
        self.linear, self.k, self.gain = linear, k, gain
        with torch.no_grad():
            linear.weight[:k] /= gain
            linear.bias[:k] /= gain

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.linear(x)
        return torch.cat([out[..., : self.k] * self.gain, out[..., self.k :]], dim=-1)


class _SplitHead(nn.Module):
    """The head with its first ``k`` outputs (the flight's Beta parameters) read as usual and the
    phase outputs given by :meth:`phases` (subclasses)."""

    def __init__(self, linear: nn.Linear, k: int) -> None:
        super().__init__()
        self.linear, self.k = linear, k

    def phases(self, x: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        flight = nn.functional.linear(x, self.linear.weight[: self.k], self.linear.bias[: self.k])
        return torch.cat([flight, self.phases(x)], dim=-1)


class _DetachedPhases(_SplitHead):
    """The phase outputs read a detached copy of the last hidden layer.

    The phases' gradient then reaches their own head rows only; the hidden layers learn from the
    flight alone.
    """

    def phases(self, x: torch.Tensor) -> torch.Tensor:
        return nn.functional.linear(x.detach(), self.linear.weight[self.k :], self.linear.bias[self.k :])


class _ConstantPhases(_SplitHead):
    """The phase outputs are a learned constant (the head's phase bias alone).

    The phase logits do not depend on the state, like SB3's state-independent ``log_std``, so
    the hidden layers learn from the flight alone and the phases are one vector (the bias is in
    the head: global).
    """

    def phases(self, x: torch.Tensor) -> torch.Tensor:
        return self.linear.bias[self.k :].expand(*x.shape[:-1], -1)


class _OwnConstantPhases(_SplitHead):
    """As :class:`_ConstantPhases`, with the phase logits a parameter of their own (own step size)."""

    def __init__(self, linear: nn.Linear, k: int) -> None:
        super().__init__(linear, k)
        self.phase_bias = nn.Parameter(linear.bias.detach()[k:].clone())

    def phases(self, x: torch.Tensor) -> torch.Tensor:
        return self.phase_bias.expand(*x.shape[:-1], -1)


def _scaled_step_sizes() -> None:
    """Optimizer groups may carry ``lr_scale``: their step size is the schedule's times it."""
    import stable_baselines3.common.base_class as base_class
    import stable_baselines3.common.utils as utils

    import sb3_fed.gpomdp as gpomdp

    def update_learning_rate(optimizer, learning_rate):
        for group in optimizer.param_groups:
            group["lr"] = learning_rate * group.get("lr_scale", 1.0)

    utils.update_learning_rate = base_class.update_learning_rate = update_learning_rate
    gpomdp.update_learning_rate = update_learning_rate


def _patch_head(make_head, phase_scale: float | None = None) -> None:
    """Give every hybrid policy the head ``make_head(linear, k)`` (k = the flight's outputs) and an
    optimizer over the new parameters; with ``phase_scale``, the head's own ``phase_bias`` steps
    ``phase_scale`` times the others (needs :func:`_scaled_step_sizes`)."""
    from sb3_fed.distributions import HybridDistribution
    from sb3_fed.fedpg.policies import FedPolicy

    build = FedPolicy._build

    def head_build(self, lr_schedule):
        build(self, lr_schedule)
        if isinstance(self.action_dist, HybridDistribution):
            self.action_net = make_head(
                self.action_net, 2 * self.action_dist.flight_dim
            )  # not a Linear: per-node path
            lr = lr_schedule(1)
            groups = list(self.parameters())
            if phase_scale is not None:
                own = self.action_net.phase_bias
                groups = [
                    {"params": [q for q in groups if q is not own], "lr": lr, "lr_scale": 1.0},
                    {"params": [own], "lr": lr * phase_scale, "lr_scale": phase_scale},
                ]
            self.optimizer = self.optimizer_class(groups, lr=lr, **self.optimizer_kwargs)

    FedPolicy._build = head_build


#: the variants made of others, and the parts they apply first
_COMBINED = {
    "flight-only-cartesian-slot": ("flight-only", "linear-cartesian", "flight-slot"),
    "cartesian-slot": ("linear-cartesian", "flight-slot"),
    "cartesian-slot-detach": ("linear-cartesian", "flight-slot"),
    "cartesian-slot-constant": ("linear-cartesian", "flight-slot"),
    "cartesian-slot-constant-fast": ("linear-cartesian", "flight-slot"),
}

#: each variant's run folder (before ``_seedS``), formatted with the variant's value
RUN_NAMES = {
    "flight-gain": "flightgain{value:g}_t12",
    "sgd": "sgd{value:g}",
    "body-lr": "body{value:g}",
    "flight-slot": "flightslot_t12",
    "joint-slot": "jointslot_t13",
    "linear": "linear_t12",
    "linear-cartesian": "linearcartesian_t12",
    "flight-only": "flightonly_t12",
    "local-flight-only": "localflightonly_t12",
    "beta-mean": "betamean_t12",
    "flight-only-cartesian-slot": "flightonlycartslot_t12",
    "cartesian-slot": "cartslot_t12",
    "cartesian-slot-detach": "cartslotdetach_t12",
    "cartesian-slot-constant": "cartslotconstant_t12",
    "cartesian-slot-constant-fast": "cartslotconstant{value:g}x_t12",
    "options": "options{value:g}x_t12",
}

#: the variants that patch nothing: the run's fields say it all
_FIELDS = {
    "options": lambda value: {
        "env_kwargs": {"flight": "cartesian"},
        "credit": "factored-slot",
        "phase_logits": "constant",
        "phase_lr_scale": value,
    },
}


def beta_mode_concentration(self, beta_params: torch.Tensor):
    """``BetaDistribution.proba_distribution`` by mode and concentration: alpha = 1 + mu s,
    beta = 1 + (1 - mu) s, with the mode mu = sigmoid(x_1) and one excess s = softplus(x_2)."""
    from torch.distributions import Beta

    # the mode is sigmoid(x_mu) exactly and the excess is shared, so neither output alone can
    # pin a concentration at 1 (an edge) while the other grows
    x_mu, x_s = torch.split(beta_params, self.action_dim, dim=-1)
    mu, excess = torch.sigmoid(x_mu), nn.functional.softplus(x_s)
    self._excess_alpha, self._excess_beta = mu * excess, (1.0 - mu) * excess
    self.distribution = Beta(1.0 + self._excess_alpha, 1.0 + self._excess_beta)
    return self


def patch(variant: str, value: float) -> None:
    """Apply one pilot's change to the package (this process only)."""
    if variant in _FIELDS:
        return
    if variant in _COMBINED:
        for part in _COMBINED[variant]:
            patch(part, value)
        if variant == "cartesian-slot-detach":
            _patch_head(_DetachedPhases)
        elif variant == "cartesian-slot-constant":
            _patch_head(_ConstantPhases)
        elif variant == "cartesian-slot-constant-fast":
            _scaled_step_sizes()
            _patch_head(_OwnConstantPhases, phase_scale=value)
        return
    from sb3_fed.experiments import models
    from sb3_fed.fedpg.policies import FedPolicy

    build = FedPolicy._build
    if variant == "flight-gain":
        _patch_head(lambda linear, k: _ScaledFlight(linear, k, value))
    elif variant == "sgd":
        kwargs = models.policy_kwargs

        def sgd_kwargs(spec):
            return {**kwargs(spec), "optimizer_class": torch.optim.SGD, "optimizer_kwargs": {}}

        models.policy_kwargs = sgd_kwargs
    elif variant == "body-lr":
        _scaled_step_sizes()

        def body_build(self, lr_schedule):
            build(self, lr_schedule)
            body = [p for name, p in self.named_parameters() if not name.startswith("action_net.")]
            lr = lr_schedule(1)
            groups = [
                {"params": body, "lr": lr * value, "lr_scale": value},
                {"params": list(self.action_net.parameters()), "lr": lr, "lr_scale": 1.0},
            ]
            self.optimizer = self.optimizer_class(groups, lr=lr, **self.optimizer_kwargs)

        FedPolicy._build = body_build
    elif variant in ("flight-slot", "joint-slot"):
        import sb3_fed.credit as credit
        from sb3_fed.estimators import reward_to_go

        def slot_weights(rewards, mask, gamma, normalize=True, eps=1e-8, discount_weighting=False):
            weights = reward_to_go(rewards, mask, gamma)
            if normalize:
                weights = credit.slot_baselined_rewards(weights, mask, eps)
            if discount_weighting:
                steps = torch.arange(rewards.shape[-1], dtype=rewards.dtype, device=rewards.device)
                weights = weights * gamma**steps
            return (weights * mask).detach()

        credit.gpomdp_weights = slot_weights
    elif variant in ("linear", "linear-cartesian"):
        if variant == "linear-cartesian":
            import sagin_envs.simulator as simulator

            def fly_cartesian(position, flight, config):
                # flight in [0, 1]^2 -> displacement v_max (2 f - 1), capped at v_max (C3)
                step = config.v_max * (2.0 * flight - 1.0)
                norm = np.linalg.norm(step, axis=-1, keepdims=True)
                step = step * np.minimum(1.0, config.v_max / np.maximum(norm, 1e-12))
                moved = position.copy()
                moved[:, :2] += step
                area = np.asarray(config.area)
                moved[:, :2] = np.clip(moved[:, :2], -area, area)
                return moved

            simulator.fly = fly_cartesian
    elif variant == "beta-mean":
        from sb3_fed.distributions import BetaDistribution

        BetaDistribution.proba_distribution = beta_mode_concentration
    elif variant in ("flight-only", "local-flight-only"):
        import sagin_envs.simulator as simulator
        import sb3_fed.credit as credit

        step = simulator.HotspotSimulator.step

        def equal_phase_step(self, rng, flight, ris):
            return step(self, rng, flight, np.zeros_like(ris))

        def no_phase_credit(rewards, mask, *args, **kwargs):
            return torch.zeros_like(rewards)

        simulator.HotspotSimulator.step = equal_phase_step
        credit.immediate_weights = no_phase_credit
        if variant == "local-flight-only":
            from sb3_fed.fedpg.fedpg import FedPG

            personalize = FedPG._personalize

            def all_local(self, gradients, nodes):
                decision = personalize(self, gradients, nodes)
                self._partition[:] = self._n_layers  # every layer the node's own, trained locally
                return decision

            FedPG._personalize = all_local
    else:
        raise ValueError(f"unknown variant {variant!r}")


def train(variant: str, value: float, seed: int) -> None:
    import optuna

    from sb3_fed.experiments.training import run_one
    from sb3_fed.experiments.tuning import StudyConfig, _final_rate, trial_spec

    joint = variant == "joint-slot"
    head = "linear" if variant.startswith("linear") else "sigmoid"
    config = StudyConfig(method="fedpg-ap", head=head, credit="joint" if joint else "factored")
    study_dir, best = (JOINT_DIR, JOINT_BEST) if joint else (STUDY_DIR, BEST_TRIAL)
    study = optuna.load_study(study_name=study_dir.name, storage=f"sqlite:///{study_dir / 'study.db'}")
    params = dict(study.trials[best].params)
    if variant == "sgd":  # one step size for master and nodes
        params.update(learning_rate=value, lr_mode="tied")
        params.pop("local_learning_rate", None)
    spec = trial_spec(config, params, RUN_NAMES[variant].format(value=value), seed)
    if variant in _FIELDS:
        spec = spec.replace(**_FIELDS[variant](value))
    run_dir = HERE / spec.run_id
    run_one(spec, run_dir)
    print(f"{variant} {value:g} seed {seed}: final {_final_rate(spec, run_dir, config):.1f} kbps")


def saturation(run_dir: str) -> None:
    """Share of saturated units (|tanh| > 0.99) of each hidden layer, and their spread over 50 states."""
    from sb3_fed.experiments.models import load_model, make_run_federation

    model, spec = load_model(Path(run_dir))
    env = make_run_federation(spec).make_vec_env(0, 50)
    obs, _ = env.reset(seed=5)
    policy = model.node_policies[0]
    with torch.no_grad():
        h = policy.extract_features(torch.as_tensor(obs, dtype=torch.float32), policy.features_extractor)
        for index, layer in enumerate(policy.policy_net):
            h = layer(h)
            if isinstance(layer, nn.Tanh):
                saturated = float((h.abs() > 0.99).float().mean())
                spread = float(h.std(dim=0).mean())
                print(f"layer {index}: saturated {saturated:.4f}, std over states {spread:.2e}")
        head = policy.action_net(h)
    print(f"head outputs, std over states: {np.round(head.std(dim=0).mean().item(), 6)}")


def flight_beta(run_dir: str) -> None:
    """Each node's flight Betas on 20 states of its hotspot: mean concentrations, the mode, the yaw's std."""
    from sb3_fed.experiments.models import load_model, make_run_federation

    model, spec = load_model(Path(run_dir))
    federation = make_run_federation(spec)
    for n, policy in enumerate(model.node_policies):
        obs, _ = federation.make_vec_env(n, 20).reset(seed=5)
        with torch.no_grad():
            dist = policy.get_distribution(torch.as_tensor(obs, dtype=torch.float32))
            modes = dist.flight_dist.mode().mean(dim=0)
        beta = dist.flight_dist.distribution
        alpha, b = beta.concentration1.mean(dim=0), beta.concentration0.mean(dim=0)
        print(
            f"node {n}: yaw Beta({alpha[0]:.2f}, {b[0]:.2f}) mode {modes[0]:.3f} std {beta.stddev.mean(dim=0)[0]:.3f}; "
            f"distance Beta({alpha[1]:.2f}, {b[1]:.2f}) mode {modes[1]:.3f}"
        )


def open_loop(seed: int, directions: int = 16, distances: tuple[float, ...] = (0.25, 0.5, 1.0)) -> None:
    """The best open-loop policy of one form per node: equal phases and one straight flight.

    Every (yaw, distance) of a grid is played on the tuning validation's environments of each
    node (10 per node, seed 3,000,017 + n); the best one is an upper bound for the constant
    policies that a saturated network plays (for that grid), chosen on the very environments
    it is scored on.
    """
    from sagin_envs import make_federation
    from sb3_fed.evaluation import validate

    federation = make_federation(n_hotspots=5, seed=seed)
    best = []
    for n in range(federation.n_nodes):
        rates = {}
        for k in range(directions):
            for distance in distances:
                flight = np.array([k / directions, distance], dtype=np.float32)

                def act(obs, info, flight=flight):
                    batch = obs.shape[0]
                    return {
                        "flight": np.tile(flight, (batch, 1)),
                        "ris": np.zeros((batch, federation.config.n_elements), dtype=np.int64),
                    }

                make = lambda b, n=n: federation.make_vec_env(n, b)  # noqa: E731
                rates[(k / directions, distance)] = validate(
                    act, make, n_runs=10, seed=3_000_017 + n
                ).mean_rate
        (yaw, distance), rate = max(rates.items(), key=lambda item: item[1])
        best.append(rate)
        print(
            f"seed {seed} node {n}: best straight flight yaw {yaw:.4f} turn, distance {distance} v_max: {rate:.1f} kbps"
        )
    print(f"seed {seed}: mean over nodes {np.mean(best):.1f} kbps")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("command", choices=["train", "decompose", "saturation", "flight-beta", "open-loop"])
    parser.add_argument(
        "variant",
        choices=[*RUN_NAMES, "none"],
    )
    parser.add_argument("value", type=float)
    parser.add_argument("run_dir", nargs="?")
    parser.add_argument("--seed", type=int, default=101)
    parser.add_argument("--json")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.variant != "none":
        patch(args.variant, args.value)
    if args.command == "train":
        train(args.variant, args.value, args.seed)
    elif args.command == "saturation":
        saturation(args.run_dir)
    elif args.command == "flight-beta":
        flight_beta(args.run_dir)
    elif args.command == "open-loop":
        open_loop(args.seed)
    else:
        from sb3_fed.cli import main as cli

        argv = ["decompose", args.run_dir, "--runs", "10", "--seed", "3000017"]
        raise SystemExit(cli(argv + (["--json", args.json] if args.json else [])))


if __name__ == "__main__":
    main()
