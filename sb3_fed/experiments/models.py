"""Building a run: its federation and its model, and loading a stored run's model.

:func:`make_run_federation` makes the hotspots of a :class:`~sb3_fed.experiments.grid.RunSpec`
(``sagin_envs.make_federation``; for a stock-SB3 local learner its hybrid action is flattened to a
Box); :func:`build_model` the method's algorithm on it (FedPG-AP / -NP / -FP,
:class:`~sb3_fed.IndependentSVRPG`, or FedPG with PPO / A2C nodes); :func:`load_model` a run
folder's ``model.zip`` or ``checkpoint.zip`` with the right class; :func:`make_model` a model with
a shipped hyperparameter file's settings, as ``sagin-fed train`` builds it.
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

import stable_baselines3
from stable_baselines3.common.utils import LinearSchedule
from torch import nn

from sagin_envs.federation import make_federation
from sagin_envs.files import atomic_path
from sb3_fed import FederatedPolicyGradient, FedPG, IndependentSVRPG
from sb3_fed.common.federation import Federation
from sb3_fed.experiments import hparams as hp
from sb3_fed.experiments.grid import CARTPOLE, EXPERIMENTS, METHODS, RunSpec
from sb3_fed.experiments.results import MODEL_FILE, read_run_config
from sb3_fed.local_learners import flatten_hybrid_federation
from sb3_fed.rollout import FederatedVecEnv


def make_run_federation(spec: RunSpec) -> Federation | FederatedVecEnv:
    """The run's federation: ``make_federation(n_hotspots, seed=federation_seed, **env_kwargs)``;
    for a local-learner method wrapped by ``flatten_hybrid_federation`` (stock SB3 algorithms take
    the hybrid action as a Box); for ``env_id="CartPole-v1"`` ``n_hotspots`` CartPole nodes.

    :param spec: the run
    """
    if spec.env_id == CARTPOLE:  # N identical nodes (each samples its B traces from its own copies)
        return FederatedVecEnv.from_spec(CARTPOLE, spec.n_hotspots)
    federation = make_federation(n_hotspots=spec.n_hotspots, seed=spec.federation_seed, **spec.env_kwargs)
    if spec.uses_local_learner:
        federation = flatten_hybrid_federation(federation)
    return federation


def model_class(method: str) -> type:
    """The algorithm class of ``method``: :class:`~sb3_fed.IndependentSVRPG` for ``svrpg``, else FedPG.

    :param method: one of :data:`~sb3_fed.experiments.grid.METHODS`
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; valid methods: {', '.join(METHODS)}")
    return IndependentSVRPG if method == "svrpg" else FedPG


def build_model(
    spec: RunSpec, federation: Federation | None = None, verbose: int = 0
) -> FederatedPolicyGradient:
    """A new model for ``spec`` on its federation.

    :param spec: the run
    :param federation: the federation (default: :func:`make_run_federation`)
    :param verbose: the model's verbosity
    """
    settings = dict(METHODS[spec.method][1])
    learner = settings.pop("local_learner", None)
    if learner is not None:
        settings["local_learner"] = getattr(stable_baselines3, learner)
        settings["local_learner_kwargs"] = dict(spec.local_learner_kwargs)
        settings["local_learner_n_envs"] = spec.local_learner_n_envs
        settings["master"] = None  # the SVRPG master needs a FedPolicy; FedAvg-style server step
    federation = make_run_federation(spec) if federation is None else federation
    common: dict[str, Any] = dict(
        local_batch=spec.local_batch,
        master_batch=spec.master_batch,
        learning_rate=step_size(spec, spec.learning_rate),
        gamma=spec.gamma,
        policy_kwargs=policy_kwargs(spec),
        seed=spec.seed,
        verbose=verbose,
        device="cpu",
    )
    if learner is None:  # the native estimator's settings (a RunSpec refuses them with a local learner)
        common.update(credit=spec.credit, iw_clip=spec.iw_clip)
        if spec.local_learning_rate is not None:
            settings["local_learning_rate"] = step_size(spec, spec.local_learning_rate)
    cls = model_class(spec.method)
    if spec.method == "svrpg":
        return cls("HybridMlpPolicy", federation, **common)
    policy = "HybridMlpPolicy"
    if spec.env_id == CARTPOLE:  # FedPG-BR's setting (grid.CARTPOLE_SETTINGS): ReLU, its inner loop
        policy = "MlpPolicy"
        settings["inner_loop"] = "fedpg_br"
    # set only when not the defaults, so the runs before these fields build the very same model
    if spec.aggregation != "mean":
        settings["aggregation"] = spec.aggregation
    if spec.faults:
        settings["faults"] = dict(spec.faults)
    if spec.node_momentum:
        settings["node_momentum"] = spec.node_momentum
    model = cls(
        policy,
        federation,
        e0=spec.e0,
        thresholds=spec.thresholds,
        threshold_mode=spec.threshold_mode,
        **settings,
        **common,
    )
    return model


def make_model(
    method: str = "fedpg-ap",
    hparams: str | os.PathLike | None = "tuned",
    budget: str = "paper",
    seed: int = 0,
    federation_seed: int = 0,
    verbose: int = 0,
) -> FederatedPolicyGradient:
    """A new model with a hyperparameter file's settings, on its federation (what ``sagin-fed train
    --method METHOD --hparams HPARAMS`` trains): the file's entry for ``method`` on top of the
    budget's settings, env options included (e.g. ``flight="cartesian"`` of ``tuned-beyond-paper``).

    :param method: one of :data:`~sb3_fed.experiments.grid.METHODS`
    :param hparams: a shipped file's name (:data:`~sb3_fed.experiments.hparams.SHIPPED`) or a YAML path;
        None: the budget's settings. A file without an entry for ``method`` at ``budget`` is an error
    :param budget: the base settings (``paper``, ``quick`` or ``test``); a file's entries are for a budget's env
    :param seed: the training seed
    :param federation_seed: the seed of the hotspot profiles
    :param verbose: the model's verbosity
    :return: the model; ``model.learn(spec.total_traces)`` with the budget's traces, e.g.
        ``model.learn(30_000)`` at the paper budget
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {list(METHODS)}, got {method!r}")
    settings: dict[str, Any] = {}
    if hparams is not None:
        entries = hp.settings_for(hp.load(hparams), budget)
        if method not in entries:
            raise ValueError(
                f"hparams {str(hparams)!r} has no entry for method {method!r} at budget {budget!r} (env key "
                f"{hp.env_key(budget)!r}; it has {sorted(entries) or 'none'}): pass hparams=None for the budget's settings"
            )
        settings = entries[method]
    spec = RunSpec.from_budget(method, budget, **settings, seed=seed, federation_seed=federation_seed)
    return build_model(spec, verbose=verbose)


def step_size(spec: RunSpec, rate: float) -> float | LinearSchedule:
    """A step size of ``spec``'s model: ``rate``, or with ``lr_floor < 1`` SB3's linear schedule
    from ``rate`` (progress remaining 1) to ``lr_floor x rate`` (progress remaining 0).

    :param spec: the run
    :param rate: its initial step size (``learning_rate`` or ``local_learning_rate``)
    """
    if spec.lr_floor == 1.0:
        return rate  # a float, as the runs before ``lr_floor`` were built
    return LinearSchedule(rate, spec.lr_floor * rate, 1.0)


def policy_kwargs(spec: RunSpec) -> dict[str, Any]:
    """``policy_kwargs`` of ``spec``'s model: the network, and the head and optimizer settings that
    differ from :class:`~sb3_fed.FedPolicy`'s defaults (so a run at the defaults builds exactly the
    policy the stored results were trained with).

    :param spec: the run
    """
    defaults = RunSpec.LATER_FIELDS
    kwargs: dict[str, Any] = {"net_arch": list(spec.net_arch)}
    if spec.env_id == CARTPOLE:  # FedPG-BR's CartPole policy is 16-16 ReLU
        kwargs["activation_fn"] = nn.ReLU
    if spec.output_activation is not None:
        kwargs["output_activation"] = spec.output_activation
    if spec.head_gain != defaults["head_gain"]:
        kwargs["head_gain"] = spec.head_gain
    if spec.phase_logits != defaults["phase_logits"]:
        kwargs["phase_logits"] = spec.phase_logits
        kwargs["phase_lr_scale"] = spec.phase_lr_scale
    if spec.element_lr_scale != defaults["element_lr_scale"]:
        kwargs["element_lr_scale"] = spec.element_lr_scale
    if spec.adam_betas != defaults["adam_betas"] or spec.adam_eps != defaults["adam_eps"]:
        kwargs["optimizer_kwargs"] = {"betas": tuple(spec.adam_betas), "eps": spec.adam_eps}
    return kwargs


def load_model(run_dir: str | os.PathLike, file: str = MODEL_FILE, env: Any = None) -> tuple[Any, RunSpec]:
    """Load a run's model (``model.zip`` or ``checkpoint.zip``) with the right class.

    :param run_dir: the run folder (with ``config.json``)
    :param file: which model file
    :param env: the federation to continue on, or None (prediction only)
    :return: the model and the run's spec
    """
    run_dir = Path(run_dir)
    spec = read_run_config(run_dir)
    if not (run_dir / file).exists():
        raise FileNotFoundError(f"{run_dir / file} does not exist: {missing_model_hint(spec)}")
    return model_class(spec.method).load(run_dir / file, env=env, device="cpu"), spec


def missing_model_hint(spec: RunSpec) -> str:
    """Why a finished run can lack its model, and how to get one (for error messages)."""
    command = (
        f"sagin-fed run {spec.experiment} --budget {spec.budget} --out NEW_DIR"
        if spec.experiment in EXPERIMENTS
        else "sagin-fed train with the run's settings"
    )
    return (
        "models are not stored with committed results (config.json, metrics.csv and DONE are); "
        f"train the run on this machine: {command} (on another machine float rounding differs, so the "
        "new run will not repeat the stored metrics exactly)"
    )


def save_model(model: Any, path: Path) -> None:
    """``model.save()`` to ``path`` atomically (through memory, so no half-written zip is ever visible)."""
    buffer = io.BytesIO()
    model.save(buffer)
    with atomic_path(path) as tmp:
        tmp.write_bytes(buffer.getvalue())


__all__ = [
    "build_model",
    "load_model",
    "make_run_federation",
    "missing_model_hint",
    "model_class",
    "policy_kwargs",
    "save_model",
]
