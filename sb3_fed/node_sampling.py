"""Sampling the traces of all N nodes in one batched pass (paper Alg. 1, lines 9-10).

:func:`sample_nodes` steps the N nodes' VectorEnvs (B copies each) in lockstep: every step is
one stacked forward of all N x B rows (:class:`~sb3_fed.stacked.StackedMLP`), one action draw
per node and one ``env.step`` per node. The forward keeps every layer's activations, so the
local gradient (:meth:`StackedMLP.gradients`) needs no second forward: the sampling pass's
activations are the gradient's activations.

Random numbers: node n draws from its own ``torch.Generator`` seeded with its torch seed, so its
traces depend on its seeds only, not on the nodes batched with it; sampling one node alone (a
Flower client) gives the same traces. The draws are the same calls, in the same order and on the
same shapes, as the distributions' ``sample()`` under ``torch.manual_seed(torch_seed)`` (what
:func:`~sb3_fed.rollout.sample_traces` does inside FedPG's ``fork_rng``), so the random streams
are identical to the global-RNG path; the actions are too as long as the forward gives the same
floats (checked by the tests: it does on CPU for one thread).

Each node's traces follow :func:`~sb3_fed.rollout.sample_traces`: a trace ends at its copy's
first termination or truncation, later steps are masked out, and the Gymnasium autoreset modes
NEXT_STEP, SAME_STEP and DISABLED are handled the same way. A node whose copies have all ended
stops stepping its env; its rows in later steps of the batched forward are masked padding.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.distributions import (
    BernoulliDistribution,
    CategoricalDistribution,
    DiagGaussianDistribution,
    Distribution,
    MultiCategoricalDistribution,
)
from torch.nn import functional as F

from sb3_fed.distributions import HybridDistribution
from sb3_fed.rollout import (
    DEFAULT_MAX_STEPS,
    TraceBatch,
    final_step_info,
    obs_to_tensor,
    take_rows,
    terminal_observations,
    to_env_actions,
)
from sb3_fed.stacked import StackedActivations, StackedMLP, distribution_log_probs

# Start of the activation buffers, in steps; they double when a longer episode needs it.
INITIAL_CAPACITY = 32


def node_generators(torch_seeds: Sequence[int], device: th.device | str = "cpu") -> list[th.Generator]:
    """
    One ``torch.Generator`` per node, seeded like ``torch.manual_seed(seed)`` seeds the global one.

    :param torch_seeds: The nodes' torch seeds.
    :param device: Device of the generators (that of the policies).
    :return: The generators.
    """
    return [th.Generator(device=device).manual_seed(int(seed)) for seed in torch_seeds]


def _hybrid_sample(
    dist: HybridDistribution,
    head: th.Tensor,
    generators: Sequence[th.Generator],
    active: Sequence[int],
    constant_logits: bool = False,
) -> tuple[th.Tensor, th.Tensor]:
    # As HybridDistribution.sample: the Betas through Dirichlet([alpha, beta]) (what torch's Beta
    # does), then one uniform per element inverted on the cdf; per node, flight before phases.
    # The log-likelihood reuses the sampling's log-softmax (the same values log_prob computes).
    # With constant_logits every row holds the same phase logits (a head constant): the softmax and
    # the cdf are computed on one row, which gives the very same values and draws.
    flight_dim, n_elements, n_levels = dist.flight_dim, dist.n_elements, dist.n_levels
    n_nodes, n_rows = head.shape[:2]
    beta_params, logits = th.split(head, [2 * flight_dim, n_elements * n_levels], dim=-1)
    x_alpha, x_beta = th.split(beta_params, flight_dim, dim=-1)
    concentration = th.stack([1.0 + F.softplus(x_alpha), 1.0 + F.softplus(x_beta)], dim=-1)
    logits = logits.reshape(n_nodes, n_rows, n_elements, n_levels)
    if constant_logits:
        logits = logits[:, :1]
    if dist.output_activation == "sigmoid":
        logits = th.sigmoid(logits)
    level_log_probs = th.log_softmax(logits, dim=-1)
    cdf = level_log_probs.exp().cumsum(dim=-1)
    flight = th.zeros((n_nodes, n_rows, flight_dim), dtype=head.dtype, device=head.device)
    u = th.zeros((n_nodes, n_rows, n_elements, 1), dtype=cdf.dtype, device=cdf.device)
    for node in active:
        gen = generators[node]
        flight[node] = th._sample_dirichlet(concentration[node], generator=gen)[..., 0]
        u[node] = th.rand((n_rows, n_elements, 1), dtype=cdf.dtype, device=cdf.device, generator=gen)
    eps = dist.flight_dist.epsilon
    flight = flight.clamp(eps, 1.0 - eps)
    if constant_logits:
        # one sorted cdf per element, every row's uniform searched in it: (N, M, C) and (N, M, B)
        values = (u * cdf[..., -1:]).squeeze(-1).transpose(1, 2).contiguous()
        ris = th.searchsorted(cdf[:, 0], values, right=True).transpose(1, 2).unsqueeze(-1)
        ris = ris.clamp_max(n_levels - 1)
        level_log_probs = level_log_probs.expand(n_nodes, n_rows, n_elements, n_levels)
    else:
        ris = th.searchsorted(cdf, u * cdf[..., -1:], right=True).clamp_max(n_levels - 1)
    flight_log_probs = dist.flight_dist.proba_distribution(beta_params.reshape(-1, 2 * flight_dim)).log_prob(
        flight.reshape(-1, flight_dim)
    )
    ris_log_probs = level_log_probs.gather(-1, ris).squeeze(-1).sum(dim=-1)
    log_probs = flight_log_probs.reshape(n_nodes, n_rows) + ris_log_probs
    actions = th.cat([flight, ris.squeeze(-1).to(flight.dtype)], dim=-1)
    inactive = [node for node in range(n_nodes) if node not in set(active)]
    actions[inactive] = 0.0
    log_probs[inactive] = 0.0
    return actions, log_probs


def _categorical_draw(logits: th.Tensor, generator: th.Generator) -> th.Tensor:
    # As torch's Categorical(logits=...).sample(): multinomial on the normalised probabilities
    probs = th.distributions.Categorical(logits=logits, validate_args=False).probs
    return th.multinomial(probs, 1, True, generator=generator).squeeze(-1)


def sample_actions(
    action_dist: Distribution,
    head_out: th.Tensor,
    generators: Sequence[th.Generator],
    active: Sequence[int] | None = None,
    extras: dict[str, th.Tensor] | None = None,
    constant_logits: bool = False,
) -> tuple[th.Tensor, th.Tensor]:
    """
    Sample one action per row of every node, node n from ``generators[n]``, and its log-likelihood.

    The draws are those of the distribution's ``sample()`` on node n's (B, P) head outputs
    with the global generator seeded as ``generators[n]``: Beta through ``_sample_dirichlet``,
    the batched categorical through one uniform per element and ``searchsorted`` on the cdf,
    SB3's Categorical and MultiCategorical through ``multinomial`` (one call per action
    dimension, as SB3 loops), Bernoulli through ``bernoulli`` and the Gaussian through ``normal``.

    :param action_dist: The distribution object of the stacked policies.
    :param head_out: Head outputs, (N, B, P), float32.
    :param generators: One generator per node.
    :param active: The nodes to sample (default: all); the others' rows get zeros and draw nothing.
    :param extras: Stacked extra parameters (``{"log_std": (N, d)}`` for the Gaussian).
    :param constant_logits: The hybrid action's phase logits are the same in every row (the head
        constant of ``FedPolicy(phase_logits="constant")``): its softmax is computed once per node.
        The draws are the same as without it.
    :return: Actions (N, B, action_dim...) in the policy's flat representation (int64 for the
        categorical ones, float otherwise), and their log-likelihoods (N, B) (zero on inactive
        nodes' rows), detached.
    """
    n_nodes, n_rows = head_out.shape[:2]
    if len(generators) != n_nodes:
        raise ValueError(f"generators: expected {n_nodes} (one per node), got {len(generators)}")
    active = list(range(n_nodes) if active is None else active)
    with th.no_grad():
        if isinstance(action_dist, HybridDistribution):
            return _hybrid_sample(action_dist, head_out, generators, active, constant_logits)
        if isinstance(action_dist, CategoricalDistribution):
            out = head_out.new_zeros((n_nodes, n_rows), dtype=th.long)
            for node in active:
                out[node] = _categorical_draw(head_out[node], generators[node])
        elif isinstance(action_dist, MultiCategoricalDistribution):
            dims = list(action_dist.action_dims)
            splits = th.split(head_out, dims, dim=-1)
            out = head_out.new_zeros((n_nodes, n_rows, len(dims)), dtype=th.long)
            for node in active:
                for k, logits in enumerate(splits):
                    out[node, :, k] = _categorical_draw(logits[node], generators[node])
        elif isinstance(action_dist, BernoulliDistribution):
            probs = th.sigmoid(head_out)
            out = th.zeros_like(probs)
            for node in active:
                out[node] = th.bernoulli(probs[node], generator=generators[node])
        elif isinstance(action_dist, DiagGaussianDistribution):
            if extras is None or "log_std" not in extras:
                raise ValueError("extras: the diagonal Gaussian needs the stacked 'log_std'")
            std = th.ones_like(head_out) * extras["log_std"].exp().unsqueeze(1)
            out = th.zeros_like(head_out)
            for node in active:
                out[node] = th.normal(head_out[node], std[node], generator=generators[node])
        else:
            raise ValueError(f"action_dist: unsupported distribution {type(action_dist).__name__}")
        log_probs = distribution_log_probs(action_dist, head_out, out, extras)
        log_probs[[node for node in range(n_nodes) if node not in set(active)]] = 0.0
    return out, log_probs


def _autoreset_mode(env: VectorEnv) -> AutoresetMode:
    mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
    return AutoresetMode(mode) if isinstance(mode, str) else mode


def _default_max_steps(env: VectorEnv) -> int:
    spec_steps = getattr(getattr(env, "spec", None), "max_episode_steps", None)
    return int(spec_steps) if spec_steps else DEFAULT_MAX_STEPS


def _grow(buffers: StackedActivations, stacked: StackedMLP, n_rows: int) -> StackedActivations:
    grown = stacked.allocate(n_rows)
    used = buffers.n_rows
    for old, new in zip(
        [buffers.inputs, *buffers.hidden, buffers.head_out], [grown.inputs, *grown.hidden, grown.head_out]
    ):
        new[:, :used].copy_(old)
    return grown


def sample_nodes(
    envs: Sequence[VectorEnv],
    stacked: StackedMLP,
    seeds: Sequence[tuple[int | None, int]],
    max_steps: int | None = None,
) -> tuple[list[TraceBatch], StackedActivations]:
    """
    Sample one complete trace from each of the B copies of each node's env, all nodes in one pass.

    Node n's env is reset with its env seed and its actions are drawn from a generator seeded
    with its torch seed (:func:`node_generators`), so its traces equal those of sampling it alone
    (``sample_nodes([env_n], StackedMLP([policy_n]), [seeds[n]])``) and, up to the forward's
    floating-point order, those of :func:`~sb3_fed.rollout.sample_traces` under
    ``torch.manual_seed(torch_seed)``.

    :param envs: One VectorEnv per node, all with the same ``num_envs`` B.
    :param stacked: The stacked node policies (``stacked.n_nodes == len(envs)``), parameters loaded.
    :param seeds: ``(env_seed, torch_seed)`` per node.
    :param max_steps: Cap on the trace length (default: each env spec's ``max_episode_steps``, else
        :data:`~sb3_fed.rollout.DEFAULT_MAX_STEPS`).
    :return: One :class:`~sb3_fed.rollout.TraceBatch` per node, as ``sample_traces`` returns it, and
        the activations of every step, rows step-major (row ``t * B + i`` is step t of copy i), padded
        to the longest node's T (use :class:`~sb3_fed.stacked.TraceGrid` with the same T).
    """
    envs = list(envs)
    n_nodes = len(envs)
    if n_nodes != stacked.n_nodes:
        raise ValueError(f"envs: expected {stacked.n_nodes} envs (one per stacked policy), got {n_nodes}")
    if len(seeds) != n_nodes:
        raise ValueError(f"seeds: expected {n_nodes} (env_seed, torch_seed) pairs, got {len(seeds)}")
    n_envs = envs[0].num_envs
    for node, env in enumerate(envs):
        if env.num_envs != n_envs:
            raise ValueError(f"envs[{node}] has num_envs={env.num_envs}, envs[0] {n_envs}: all must be equal")
    if max_steps is not None and max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    caps = [max_steps if max_steps is not None else _default_max_steps(env) for env in envs]
    autoresets = [_autoreset_mode(env) for env in envs]
    device = stacked.device
    generators = node_generators([torch_seed for _, torch_seed in seeds], device=device)

    observations = [env.reset(seed=env_seed)[0] for env, (env_seed, _) in zip(envs, seeds)]
    obs = [th.as_tensor(np.asarray(o), device=device) for o in observations]
    running = [np.ones(n_envs, dtype=bool) for _ in range(n_nodes)]
    active = list(range(n_nodes))
    records: list[dict[str, list[th.Tensor]]] = [
        {"obs": [], "actions": [], "rewards": [], "mask": [], "log_probs": []} for _ in range(n_nodes)
    ]
    successes = [np.full(n_envs, np.nan) for _ in range(n_nodes)]
    final_obs: list[Any] = [None] * n_nodes
    buffers = stacked.allocate(min(max(caps), INITIAL_CAPACITY) * n_envs)
    t = 0
    while active:
        if (t + 1) * n_envs > buffers.n_rows:
            buffers = _grow(buffers, stacked, 2 * buffers.n_rows)
        step = buffers.rows(t * n_envs, (t + 1) * n_envs)
        head = stacked.forward_into(th.stack(obs), step)
        actions, log_probs = sample_actions(
            stacked.action_dist, head, generators, active, stacked.extras, stacked.constant_phase_logits
        )
        if not isinstance(stacked.action_dist, HybridDistribution):
            actions = actions.reshape(n_nodes, n_envs, *stacked.action_space.shape)
        t += 1
        still_active = []
        for node in active:
            env = envs[node]
            node_actions = actions[node]
            next_obs, rewards, terminated, truncated, infos = env.step(
                to_env_actions(node_actions.cpu().numpy(), env.single_action_space)
            )
            record = records[node]
            record["obs"].append(obs[node])
            record["actions"].append(node_actions)
            record["mask"].append(th.as_tensor(running[node].copy(), device=device))
            record["rewards"].append(
                th.as_tensor(np.where(running[node], rewards, 0.0), dtype=th.float32, device=device)
            )
            record["log_probs"].append(log_probs[node])
            done = np.logical_or(terminated, truncated)
            # the traces ending now keep s[T] and info["is_success"], as sample_traces does
            ending = running[node] & done
            if ending.any():
                terminal = terminal_observations(next_obs, infos, ending, autoresets[node])
                final_obs[node] = take_rows(final_obs[node], terminal, ending)
                reported = final_step_info(infos, "is_success", autoresets[node])
                if reported is not None:
                    values, where = reported
                    at = ending & where
                    successes[node][at] = values[at].astype(np.float64)
            running[node] &= ~done
            if not running[node].any() or t >= caps[node]:
                if running[node].any():  # cut by the cap: s[T] is the observation after the cut
                    final_obs[node] = take_rows(final_obs[node], next_obs, running[node])
                continue
            if autoresets[node] == AutoresetMode.DISABLED and done.any():
                next_obs, _ = env.reset(options={"reset_mask": done.astype(np.bool_)})
            obs[node] = th.as_tensor(np.asarray(next_obs), device=device)
            still_active.append(node)
        active = still_active

    traces = []
    for node, record in enumerate(records):
        mask = th.stack(record["mask"], dim=1)
        traces.append(
            TraceBatch(
                observations=th.stack(record["obs"], dim=1),
                actions=th.stack(record["actions"], dim=1),
                rewards=th.stack(record["rewards"], dim=1),
                mask=mask,
                log_probs=th.stack(record["log_probs"], dim=1).float() * mask,
                successes=th.as_tensor(successes[node], dtype=th.float32, device=device),
                final_observations=obs_to_tensor(final_obs[node], device),
            )
        )
    return traces, buffers.rows(0, t * n_envs)
