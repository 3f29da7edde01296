"""Which half of a learned hybrid policy holds it back: the flight or the RIS phases.

A SAGIN action is a flight (yaw, distance, paper C3-C4; or a Cartesian step) and a phase
vector (C5). A learned policy that validates below the aligned-hover reference can fall short
on either half, and its mean rate alone does not say which. Swapping one half at a time for the reference's says
it, on the same fresh environments (the env's randomness does not depend on the actions, so
every row is paired):

=================================  ======================  ==========================
row                                flight                  phases
=================================  ======================  ==========================
``learned``                        the policy's            the policy's
``learned flight, equal phases``   the policy's            aligned-hover's (all equal)
``aligned flight, learned phases`` aligned-hover's         the policy's
``aligned-hover``                  aligned-hover's         aligned-hover's
=================================  ======================  ==========================

Measurements go with them: the policy's *phase coherence* ``|mean_m exp(j phi_m)|`` (1 for
equal phases, which add the paper's all-ones LoS terms coherently; about 0 for uniformly random
phases); the mean horizontal distance from the UAV to the served users' centroid in each slot,
for the learned flight and for aligned-hover's; and how much the policy's actions differ between
the runs of one slot (*state dependence*): the share of elements whose phase differs from the
runs' most common one, and the standard deviation of the flight values over the runs. Both are
0 for an open-loop policy, one that plays the same actions whatever it observes.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sagin_envs.actions import phases
from sagin_envs.baselines import AlignedHoverPolicy
from sb3_fed.evaluation import BatchPolicy, validate

#: the rows, in order: (name, flight from the policy?, phases from the policy?)
ROWS: tuple[tuple[str, bool, bool], ...] = (
    ("learned", True, True),
    ("learned flight, equal phases", True, False),
    ("aligned flight, learned phases", False, True),
    ("aligned-hover", False, False),
)


def hybrid_of(flight: BatchPolicy, ris: BatchPolicy) -> BatchPolicy:
    """A policy that takes its flight from one policy and its phases from another.

    :param flight: the policy whose ``"flight"`` is played
    :param ris: the policy whose ``"ris"`` is played
    """

    def act(obs: np.ndarray, info: Mapping[str, Any]) -> dict[str, Any]:
        return {"flight": flight(obs, info)["flight"], "ris": ris(obs, info)["ris"]}

    return act


def phase_coherence(ris: np.ndarray, phase_levels: int) -> np.ndarray:
    """``|mean_m exp(j 2 pi c_m / C)|`` of each phase vector (paper C5: phi = 2 pi c / C).

    :param ris: phase indices, shape (..., M)
    :param phase_levels: C
    :return: shape (...), in [0, 1]
    """
    return np.abs(np.exp(1j * phases(np.asarray(ris, dtype=np.float64), phase_levels)).mean(axis=-1))


@dataclass(frozen=True)
class NodeDecomposition:
    """One node's rows and measurements.

    :param rates_kbps: mean validated rate of each row of :data:`ROWS`
    :param coherence: the policy's mean phase coherence over runs and slots
    :param phase_spread: mean over slots and elements of the share of runs whose phase differs
        from the runs' most common phase in that slot (0: the same phases whatever the state)
    :param flight_spread: mean over slots and flight values of their standard deviation over
        the runs (0: the same flight whatever the state)
    :param distance_m: per slot, the mean distance (m) from the UAV to the served users'
        centroid before the slot's action, under the learned flight (``"learned"``) and
        under aligned-hover's (``"aligned-hover"``)
    """

    rates_kbps: dict[str, float]
    coherence: float
    phase_spread: float
    flight_spread: float
    distance_m: dict[str, np.ndarray] = field(repr=False)

    def summary(self) -> dict[str, float]:
        """Flat numbers for a table or JSON: the rows, the coherence, the two spreads and the first and
        last slots' distances."""
        out = dict(self.rates_kbps)
        out["phase_coherence"] = self.coherence
        out["phase_spread"] = self.phase_spread
        out["flight_spread"] = self.flight_spread
        for name, curve in self.distance_m.items():
            out[f"distance_m_first_{name}"] = float(curve[0])
            out[f"distance_m_last_{name}"] = float(curve[-1])
        return out


class _Recorder:
    """Wraps a policy; keeps what the decomposition measures of each slot it plays."""

    def __init__(self, policy: BatchPolicy, reference: AlignedHoverPolicy) -> None:
        self.policy = policy
        self.reference = reference
        self.distance: list[float] = []
        self.ris: list[np.ndarray] = []
        self.flight: list[np.ndarray] = []

    def __call__(self, obs: np.ndarray, info: Mapping[str, Any]) -> Any:
        self.distance.append(float(np.linalg.norm(self.reference.centroid_offset(obs), axis=-1).mean()))
        action = self.policy(obs, info)
        self.ris.append(np.asarray(action["ris"], dtype=np.int64).reshape(self.reference.num_envs, -1))
        self.flight.append(
            np.asarray(action["flight"], dtype=np.float64).reshape(self.reference.num_envs, -1)
        )
        return action

    def mean_coherence(self) -> float:
        return float(phase_coherence(np.stack(self.ris), self.reference.config.phase_levels).mean())

    def mean_phase_spread(self) -> float:
        return phase_spread(np.stack(self.ris), self.reference.config.phase_levels)

    def mean_flight_spread(self) -> float:
        return float(np.stack(self.flight).std(axis=1).mean())


def phase_spread(ris: np.ndarray, phase_levels: int) -> float:
    """Mean share of runs whose phase differs from the runs' most common one (per slot and element).

    :param ris: phase indices of one policy, shape (T, B, M): slots, runs, elements
    :param phase_levels: C
    :return: in [0, 1 - 1/B]; 0 when every run plays the same phases in each slot
    """
    ris = np.asarray(ris, dtype=np.int64)
    counts = (ris[..., None] == np.arange(phase_levels)).sum(axis=1)  # (T, M, C)
    return float(1.0 - counts.max(axis=-1).mean() / ris.shape[1])


def decompose_node(
    policy: BatchPolicy,
    make_vec_env: Callable[[int], Any],
    n_runs: int = 10,
    seed: int = 0,
) -> NodeDecomposition:
    """Validate the four rows of :data:`ROWS` for one node on the same fresh environments.

    :param policy: the node's batched policy (e.g. :func:`sb3_fed.evaluation.model_policy`)
        returning ``{"flight": ..., "ris": ...}``
    :param make_vec_env: ``num_envs -> vector env`` of the node's hotspot
    :param n_runs: fresh environments (>= 2)
    :param seed: seed of the environments, the same for every row
    """
    shape_env = make_vec_env(int(n_runs))  # aligned-hover reads only the config and the batch size from it
    reference = AlignedHoverPolicy(shape_env)
    shape_env.close()
    learned, aligned = _Recorder(policy, reference), _Recorder(reference, reference)
    rates = {}
    for name, own_flight, own_phases in ROWS:
        if own_flight and own_phases:
            played: BatchPolicy = learned
        elif not own_flight and not own_phases:
            played = aligned
        else:
            played = hybrid_of(policy if own_flight else reference, policy if own_phases else reference)
        rates[name] = validate(played, make_vec_env, n_runs=n_runs, seed=seed).mean_rate
    return NodeDecomposition(
        rates_kbps=rates,
        coherence=learned.mean_coherence(),
        phase_spread=learned.mean_phase_spread(),
        flight_spread=learned.mean_flight_spread(),
        distance_m={"learned": np.asarray(learned.distance), "aligned-hover": np.asarray(aligned.distance)},
    )


def decompose_federation(
    policy_for_node: Callable[[int], BatchPolicy],
    federation: Any,
    n_runs: int = 10,
    seed: int = 0,
) -> list[NodeDecomposition]:
    """:func:`decompose_node` for each node on its own hotspot, seeded like
    :func:`sb3_fed.evaluation.validate_federation` (node n: ``seed + n``).

    :param policy_for_node: ``n -> policy`` (e.g. ``lambda n: model_policy(model, node=n)``)
    :param federation: a :func:`sagin_envs.make_federation` result
    :param n_runs: fresh environments per node
    :param seed: seed of node 0's environments
    """
    return [
        decompose_node(policy_for_node(n), lambda b, n=n: federation.make_vec_env(n, b), n_runs, seed + n)
        for n in range(federation.n_nodes)
    ]
