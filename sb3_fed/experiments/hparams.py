"""Hyperparameter files: RL-Zoo-style YAML, keyed by env id and method, loaded and validated.

A file maps an *env key* to a method to its settings, as RL Zoo's ``hyperparams/ppo.yml`` maps
an env id to the algorithm's settings (here one file holds every method)::

    SAGIN-Hotspot-v0:          # the paper budget's env and network (ENV_ID)
      fedpg-ap:
        head: sigmoid          # where the value came from, in a comment
        learning_rate: 0.01
    SAGIN-Hotspot-v0@quick:    # another budget's problem size: ENV_ID@BUDGET
      fedpg-ap:
        learning_rate: 0.003

The env key names the problem size the settings were chosen at: :data:`ENV_ID` alone is the
``paper`` budget, ``ENV_ID@NAME`` the budget ``NAME`` (``quick``, ``test``). A run whose budget or
method has no entry keeps the budget's settings.

Shipped files (``sb3_fed/hparams/``, named without ``.yml`` by ``--hparams NAME``):

- ``tuned``: the defaults of ``sagin-fed train`` and ``sagin-fed run`` (the paper's sigmoid head);
- ``tuned-factored``: the same with factored credit (``--credit factored`` picks it);
- ``tuned-beyond-paper``: FedPG-AP with the options beyond the paper (the Cartesian flight, the
  relative observation with the offsets read on 100 m, ``credit: factored-slot``, the phase
  vector tied across the elements, a step size decaying to 0.1 x) and the linear head, from their study and pilots on the tuning
  seeds (``--credit factored-slot`` picks it); FedPG-NP has its own study's values with the same
  options, FedPG-FP keeps FedPG-AP's (its study found nothing better beyond the repeat spread) and
  SVRPG keeps them too (its study's best was its first trial, these values);
- ``untuned``: the settings the stored grid ran with (linear head, the budget's learning rate).

Keys of the native methods (``fedpg-ap``, ``fedpg-np``, ``fedpg-fp``, ``svrpg``) and of the
local-learner methods (``ppo-local``, ``a2c-local``) are listed in :data:`KEYS` with their
ranges; an unknown key, a key of the other kind of method or a value out of range raises
:class:`HyperparameterError` naming the file, the entry, the key and the range.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from sagin_envs.config import FLIGHT_MODELS, HANDOVERS, LOS_MODELS, OBSERVATIONS
from sb3_fed.experiments.grid import CREDITS, METHODS, PHASE_LOGITS, Budget, RunSpec, get_budget

#: the Gymnasium id of the SAGIN hotspot env: the env key of the ``paper`` budget
ENV_ID = "SAGIN-Hotspot-v0"
#: the shipped files, by name (``sb3_fed/hparams/NAME.yml``)
SHIPPED = ("tuned", "tuned-factored", "tuned-beyond-paper", "untuned")
#: the default of ``--hparams``: the tuned file (with ``--credit factored``: ``tuned-factored``; with
#: ``--credit factored-slot``: ``tuned-beyond-paper``)
DEFAULT = "tuned"
#: heads by their file name: the linear head is FedPolicy's ``output_activation=None``
HEADS = {"linear": None, "sigmoid": "sigmoid"}
NATIVE, LEARNER, PPO = "native", "learner", "ppo"


class HyperparameterError(ValueError):
    """A hyperparameter file is malformed, or holds an unknown key or a value out of range."""


@dataclass(frozen=True)
class Key:
    """
    One setting a hyperparameter file may hold.

    :param kind: the methods it applies to: ``native`` (GPOMDP), ``learner`` (PPO and A2C), ``ppo``
    :param low: lower bound (``None``: a choice, see ``choices``)
    :param high: upper bound
    :param low_open: exclude ``low``
    :param high_open: exclude ``high``
    :param choices: the allowed values of a choice
    :param nullable: ``null`` is allowed (e.g. ``iw_clip: null``, no truncation)
    :param doc: what it sets
    """

    kind: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[Any, ...] = ()
    nullable: bool = False
    doc: str = ""

    def range_text(self) -> str:
        if self.choices:
            text = "one of " + ", ".join(map(str, self.choices))
        else:
            left, right = "(" if self.low_open else "[", ")" if self.high_open else "]"
            text = f"a number in {left}{self.low:g}, {self.high:g}{right}"
        return text + (" or null" if self.nullable else "")

    def check(self, value: Any) -> bool:
        if value is None:
            return self.nullable
        if self.choices:
            return value in self.choices
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            return False
        assert self.low is not None and self.high is not None
        above = value > self.low if self.low_open else value >= self.low
        below = value < self.high if self.high_open else value <= self.high
        return above and below


#: key -> what it sets and its range. The native keys are RunSpec fields (``head`` is
#: ``output_activation``; ``adam_beta1/2`` are ``adam_betas``); the learner keys go to
#: ``local_learner_kwargs`` (``learning_rate`` and ``gamma`` also to the RunSpec's own fields);
#: ``flight``, ``observation``, ``offset_scale``, ``los`` and ``handover`` are the env's (:data:`ENV_KEYS`), added
#: to the budget's ``env_kwargs``
KEYS: dict[str, Key] = {
    "learning_rate": Key(
        "any", 0.0, 1.0, low_open=True, doc="step size (master and nodes, or the learner's)"
    ),
    "gamma": Key("any", 0.0, 1.0, low_open=True, doc="discount of the reward-to-go"),
    "head": Key(NATIVE, choices=tuple(HEADS), doc="head of the RIS logits"),
    "credit": Key(NATIVE, choices=CREDITS, doc="credit of the phases (FedPG(credit=...))"),
    "local_learning_rate": Key(NATIVE, 0.0, 1.0, low_open=True, nullable=True, doc="nodes' step size"),
    "iw_clip": Key(NATIVE, 1.0, 1e6, nullable=True, doc="truncation of the importance weights"),
    "adam_beta1": Key(NATIVE, 0.0, 1.0, high_open=True, doc="Adam's beta1"),
    "adam_beta2": Key(NATIVE, 0.0, 1.0, high_open=True, doc="Adam's beta2"),
    "adam_eps": Key(NATIVE, 0.0, 1.0, low_open=True, doc="Adam's eps"),
    "head_gain": Key(NATIVE, 0.0, 100.0, low_open=True, doc="initial gain of the output head"),
    "phase_logits": Key("any", choices=PHASE_LOGITS, doc="phase logits from the head or one vector"),
    "phase_lr_scale": Key(
        "any", 0.0, 1e4, low_open=True, doc="step size of the phase vector, x learning_rate"
    ),
    "element_lr_scale": Key(
        NATIVE,
        0.0,
        1.0,
        low_open=True,
        doc="step size of the tied vector's element offsets, x the phase step",
    ),
    "lr_floor": Key(
        NATIVE, 0.0, 1.0, low_open=True, doc="the step sizes decay linearly to lr_floor x theirs"
    ),
    "flight": Key("any", choices=FLIGHT_MODELS, doc="the env's flight action (SystemConfig(flight=...))"),
    "observation": Key(
        "any", choices=OBSERVATIONS, doc="what the env's state holds (SystemConfig(observation=...))"
    ),
    "offset_scale": Key(
        "any",
        0.0,
        1e4,
        low_open=True,
        nullable=True,
        doc="the length (m) the users' offsets are read on (SystemConfig(offset_scale=...))",
    ),
    "los": Key("any", choices=LOS_MODELS, doc="the env's line of sight (SystemConfig(los=...))"),
    "handover": Key(
        "any", choices=HANDOVERS, doc="the env's satellite handover (SystemConfig(handover=...))"
    ),
    "ent_coef": Key(LEARNER, 0.0, 1.0, doc="entropy coefficient of PPO / A2C"),
    "gae_lambda": Key(LEARNER, 0.0, 1.0, doc="GAE lambda of PPO / A2C"),
    "max_grad_norm": Key(LEARNER, 0.0, 100.0, low_open=True, doc="gradient clipping of PPO / A2C"),
    "clip_range": Key(PPO, 0.0, 1.0, low_open=True, doc="PPO's clip range"),
}


#: the keys of the policy that the local learners' policy takes too (RunSpec fields for every method)
POLICY_KEYS = ("phase_logits", "phase_lr_scale")
#: the keys that configure the env, not the learner
ENV_KEYS = ("flight", "observation", "offset_scale", "los", "handover")


def env_key(budget: str | Budget) -> str:
    """The env key of a budget's entries: :data:`ENV_ID` for ``paper``, else ``ENV_ID@NAME``.

    :param budget: a budget or its name
    """
    name = get_budget(budget).name
    return ENV_ID if name == "paper" else f"{ENV_ID}@{name}"


def _learner(method: str) -> str | None:
    return METHODS[method][1].get("local_learner")


def _fail(source: str, where: str, message: str) -> HyperparameterError:
    return HyperparameterError(f"{source}: {where}: {message}")


def check_settings(source: str, env: str, method: str, settings: Any) -> dict[str, Any]:
    """Validate one entry (a method's settings) of a hyperparameter file.

    :param source: the file, for the message
    :param env: its env key
    :param method: the method
    :param settings: key -> value
    :raises HyperparameterError: naming the file, the entry, the key and its range
    """
    where = f"{env}.{method}"
    if method not in METHODS:
        raise _fail(source, env, f"unknown method {method!r}; valid methods: {', '.join(METHODS)}")
    if not isinstance(settings, Mapping):
        raise _fail(source, where, f"must be a mapping of settings, got {settings!r}")
    learner = _learner(method)
    out = {}
    for key, value in settings.items():
        if key not in KEYS:
            raise _fail(source, where, f"unknown key {key!r}; valid keys: {', '.join(KEYS)}")
        spec = KEYS[key]
        applies = (
            spec.kind == "any"
            or (spec.kind == NATIVE and learner is None)
            or (spec.kind == LEARNER and learner is not None)
            or (spec.kind == PPO and learner == "PPO")
        )
        if not applies:
            kind = {NATIVE: "the native methods", LEARNER: "ppo-local and a2c-local", PPO: "ppo-local"}[
                spec.kind
            ]
            raise _fail(source, where, f"key {key!r} applies to {kind} only, not {method!r}")
        if key == "local_learning_rate" and method == "svrpg" and value is not None:
            raise _fail(
                source, where, "key 'local_learning_rate' applies to the FedPG methods only, not 'svrpg'"
            )
        if not spec.check(value):
            raise _fail(source, where, f"{key} must be {spec.range_text()}, got {value!r}")
        out[key] = float(value) if isinstance(value, int) and not spec.choices else value
    if out.get("offset_scale") is not None and out.get("observation") != "relative":
        raise _fail(source, where, "key 'offset_scale' needs 'observation: relative' in the same entry")
    return out


def parse(data: Any, source: str = "<hparams>") -> dict[str, dict[str, dict[str, Any]]]:
    """Validate a loaded hyperparameter mapping: env key -> method -> settings.

    :param data: the YAML's content
    :param source: its file, for the messages
    :return: the same mapping, validated (integers of numeric keys as floats)
    :raises HyperparameterError: on any unknown env key, method or key, or a value out of range
    """
    if not isinstance(data, Mapping) or not data:
        raise HyperparameterError(f"{source}: must map env keys ({ENV_ID}, {ENV_ID}@BUDGET) to methods")
    valid_envs = [env_key(name) for name in ("paper", "quick", "test")]
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for env, methods in data.items():
        if env not in valid_envs:
            raise HyperparameterError(
                f"{source}: unknown env key {env!r}; valid env keys: {', '.join(valid_envs)}"
            )
        if not isinstance(methods, Mapping):
            raise _fail(source, env, f"must map methods to settings, got {methods!r}")
        out[env] = {method: check_settings(source, env, method, values) for method, values in methods.items()}
    return out


def resolve_path(name: str | os.PathLike) -> Path:
    """The file of ``--hparams NAME|PATH``: a shipped file's name, or a path to a YAML file.

    :param name: one of :data:`SHIPPED`, or a path
    """
    if str(name) in SHIPPED:
        return Path(str(resources.files("sb3_fed").joinpath(f"hparams/{name}.yml")))
    path = Path(name)
    if not path.exists():
        raise FileNotFoundError(
            f"hyperparameter file {name} does not exist; give a path or one of: {', '.join(SHIPPED)}"
        )
    return path


def load(name: str | os.PathLike) -> dict[str, dict[str, dict[str, Any]]]:
    """Load and validate a hyperparameter file.

    :param name: a shipped file's name (:data:`SHIPPED`) or a path
    :raises HyperparameterError: for a malformed file, an unknown key or a value out of range
    """
    import yaml

    path = resolve_path(name)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise HyperparameterError(f"{path}: not valid YAML: {error}") from None
    return parse(data, str(path))


def default_name(credit: str | None = None) -> str:
    """The shipped file ``--hparams`` defaults to: ``tuned``; ``tuned-factored`` with factored credit,
    ``tuned-beyond-paper`` with ``factored-slot``.

    :param credit: the requested credit, or None
    """
    return {"factored": "tuned-factored", "factored-slot": "tuned-beyond-paper"}.get(str(credit), DEFAULT)


def spec_settings(entry: Mapping[str, Any], method: str, budget: str | Budget = "paper") -> dict[str, Any]:
    """The :class:`~sb3_fed.experiments.grid.RunSpec` fields of one file entry.

    Native methods: the keys are RunSpec fields (``head`` -> ``output_activation``,
    ``adam_beta1/2`` -> ``adam_betas``, ``adam_eps``). Every method: the env keys (:data:`ENV_KEYS`)
    go into ``env_kwargs``, on top of the budget's. Local learners: ``learning_rate``,
    ``gamma`` and the learner keys go into ``local_learner_kwargs``, built on the budget's
    (:meth:`~sb3_fed.experiments.grid.Budget.learner_kwargs`); ``learning_rate`` and ``gamma``
    also set the RunSpec's own fields, and the policy keys (:data:`POLICY_KEYS`) are RunSpec
    fields as for the native methods.

    :param entry: a validated entry (:func:`check_settings`)
    :param method: its method
    :param budget: the runs' budget
    """
    budget = get_budget(budget)
    values = dict(entry)
    out: dict[str, Any] = {}
    env = {key: values.pop(key) for key in ENV_KEYS if key in values}
    if env:  # the env's: on top of the budget's problem size
        out["env_kwargs"] = {**budget.env_kwargs, **env}
    learner = _learner(method)
    if learner is not None:
        # the policy's, as for the native methods (HybridActorCriticPolicy has the same option)
        out.update({key: values.pop(key) for key in POLICY_KEYS if key in values})
        gamma = values.pop("gamma", 0.99)
        kwargs = budget.learner_kwargs(learner, gamma)
        kwargs.update(values)
        out["local_learner_kwargs"] = kwargs
        out["gamma"] = gamma
        if "learning_rate" in values:
            out["learning_rate"] = values["learning_rate"]
        return out
    if "head" in values:
        out["output_activation"] = HEADS[values.pop("head")]
    defaults = RunSpec.LATER_FIELDS["adam_betas"]
    if "adam_beta1" in values or "adam_beta2" in values:
        out["adam_betas"] = (values.pop("adam_beta1", defaults[0]), values.pop("adam_beta2", defaults[1]))
    out.update(values)
    return out


def settings_for(
    hparams: Mapping[str, Mapping[str, Mapping[str, Any]]], budget: str | Budget
) -> dict[str, dict[str, Any]]:
    """Method -> RunSpec fields of a loaded file at ``budget`` (empty if it has no entry there).

    :param hparams: :func:`load`'s result
    :param budget: the runs' budget
    """
    entries = hparams.get(env_key(budget), {})
    return {method: spec_settings(entry, method, budget) for method, entry in entries.items()}


def with_flags(
    settings: Mapping[str, Mapping[str, Any]],
    methods: Any,
    head: str | None = None,
    credit: str | None = None,
) -> dict[str, dict[str, Any]]:
    """``settings`` with ``--head`` and ``--credit`` on top, for the native methods among ``methods``.

    The local-learner methods have neither (a stock SB3 learner has its own head and loss), so
    the flags leave them as they are.

    :param settings: method -> RunSpec fields
    :param methods: the methods of the runs
    :param head: ``"linear"``, ``"sigmoid"`` or None (the file's)
    :param credit: ``"joint"``, ``"factored"`` or None (the file's)
    """
    out = {method: dict(values) for method, values in settings.items()}
    for method in methods:
        if _learner(method) is not None:
            continue
        values = out.setdefault(method, {})
        if head is not None:
            values["output_activation"] = HEADS[head]
        if credit is not None:
            values["credit"] = credit
    return out


def dump(
    hparams: Mapping[str, Mapping[str, Mapping[str, Any]]], comments: Mapping[str, str] | None = None
) -> str:
    """A hyperparameter file's text: env key -> method -> settings, a comment after each value.

    :param hparams: env key -> method -> settings
    :param comments: ``"ENV.METHOD.KEY"`` (or ``"ENV.METHOD"`` for the whole entry) -> where the
        value came from
    """
    import yaml

    comments = comments or {}
    lines = []
    for env, methods in hparams.items():
        lines.append(f"{env}:")
        for method, settings in methods.items():
            note = comments.get(f"{env}.{method}")
            lines.append(f"  {method}:" + (f"  # {note}" if note else ""))
            for key, value in settings.items():
                text = yaml.safe_dump(value, default_flow_style=True).strip()
                text = text.removesuffix("\n...").removesuffix("...").strip()
                note = comments.get(f"{env}.{method}.{key}")
                lines.append(f"    {key}: {text}" + (f"  # {note}" if note else ""))
    return "\n".join(lines) + "\n"


__all__ = [
    "DEFAULT",
    "ENV_ID",
    "HEADS",
    "KEYS",
    "SHIPPED",
    "HyperparameterError",
    "check_settings",
    "default_name",
    "dump",
    "env_key",
    "load",
    "parse",
    "resolve_path",
    "settings_for",
    "spec_settings",
    "with_flags",
]
