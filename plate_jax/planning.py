"""Planning: beam search over action sequences, a pure function that composes with jit, vmap and scan.

The search is written for one trajectory, with the K beams as the model's batch, and vmapped over trajectories. Each
step asks the model for the next action's log-probabilities and the next state (the paper's Algorithm 1 feeds the
predicted state and the chosen action back in), keeps the K best of the K*V candidates (`lax.top_k`) and gathers
their parents' histories and model carries (the key-value cache: one token per step). beam_size = 1 is greedy.

A planner model provides two methods, called through `model.apply`:
    plan_start(obs_O, goal_O, num_beams, horizon) -> (state_S, carry)    # s_1 = f(o_1, o_g), a carry per beam
    plan_step(states_KxS, prev_actions_K, index, carry) -> (logits_KxV, next_states_KxVxS, carry)
prev action -1 is the start (BOS); next_states_KxVxS is the state after taking each action from each beam.

Invalid inputs: `plan` marks a trajectory whose observations are not all finite (NaN, inf), or whose best plan came
out non-finite (an observation so large, 1e30, that the network overflows), with valid = False and a score and
log_prob of -inf for it and all its beams; its actions mean nothing. Search options out of range (beam_size or
horizon < 1, max_discrepancy < 0) raise a ValueError naming the argument.
"""

from __future__ import annotations

import functools
import math
import numbers
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from plate_jax import distributed
from plate_jax.data.pipeline import PlanningSet


class Beams(NamedTuple):
    """The K best plans of a trajectory, best first; a score of -inf marks a slot with no plan (fewer than K exist)."""

    actions: jax.Array  # [..., K, T] int32
    score: jax.Array  # [..., K] log_prob + prior_weight * sum_t log P(a_t | a_{t-1})
    log_prob: jax.Array  # [..., K] the model's sum_t log p(a_t | s_<=t, a_<t)
    states: jax.Array  # [..., K, T+1, S] s_1 = f(o_1, o_g), then the predicted s_hat_2..s_hat_{T+1}


class Plan(NamedTuple):
    """The best plan of each trajectory, and all K beams. valid is False for a trajectory with a non-finite
    observation or a non-finite best plan: its score and log_prob (and its beams') are -inf, its actions meaningless."""

    actions: jax.Array  # [B, T] int32
    score: jax.Array  # [B], -inf where not valid
    log_prob: jax.Array  # [B], -inf where not valid
    states: jax.Array  # [B, T+1, S]
    beams: Beams  # [B, K, ...]
    valid: jax.Array  # [B] bool


class BeamState(NamedTuple):
    """The loop state of beam_search for one trajectory, K beams (the best first once a step has run)."""

    states: jax.Array  # [K, S] the state each beam feeds to its next step
    carry: object  # the model's carry (a pytree, leading axis K), e.g. the key-value cache
    prev_actions: jax.Array  # [K] int32, -1 (BOS) before the first step
    actions: jax.Array  # [K, T] the action histories
    history: jax.Array  # [K, N, S] s_1, then the predicted states
    score: jax.Array  # [K] -inf for a beam that is not alive
    log_prob: jax.Array  # [K]


StepFn = Callable[[jax.Array, jax.Array, jax.Array, object], tuple[jax.Array, jax.Array, object]]


def beam_search(
    step_fn: StepFn,
    state_S: jax.Array,
    carry,
    *,
    horizon: int,
    beam_size: int,
    max_discrepancy: float | None = None,
    log_prior: jax.Array | None = None,
    prior_weight: float | jax.Array = 0.0,
) -> Beams:
    """Beam search for one trajectory. step_fn(states_KxS, prev_actions_K, index, carry) -> (logits_KxV,
    next_states_KxVxS, carry) scores the next action of each beam; `carry` (any pytree, leading axis K) is gathered
    along with the beams.

    max_discrepancy: prune a candidate whose log-probability is more than this below its beam's best at that step (the
    paper's discrepancy constraint; None: off). log_prior [V+1, V]: log P(a_t | a_{t-1}), the last row for t = 1,
    added to the score with prior_weight.
    """
    check_search(horizon=horizon, beam_size=beam_size, max_discrepancy=max_discrepancy)
    k = beam_size
    states_KxS = jnp.broadcast_to(state_S, (k, *state_S.shape))
    alive_K = jnp.zeros(k).at[1:].set(-jnp.inf)  # one live beam at the start
    init = BeamState(
        states=states_KxS,
        carry=carry,
        prev_actions=jnp.full((k,), -1, jnp.int32),
        actions=jnp.zeros((k, horizon), jnp.int32),
        history=jnp.zeros((k, horizon + 1, *state_S.shape), state_S.dtype).at[:, 0].set(states_KxS),
        score=alive_K,
        log_prob=alive_K,
    )

    def step(beams: BeamState, t):
        logits_KxV, next_KxVxS, carry = step_fn(beams.states, beams.prev_actions, t, beams.carry)
        log_probs_KxV = jax.nn.log_softmax(logits_KxV.astype(jnp.float32))
        num_actions = log_probs_KxV.shape[-1]
        candidates_KxV = beams.score[:, None] + log_probs_KxV
        if log_prior is not None and log_prior.shape != (num_actions + 1, num_actions):
            raise ValueError(
                f"log_prior must be [V+1, V] = {(num_actions + 1, num_actions)} for the model's {num_actions} actions, "
                f"got {log_prior.shape}"
            )
        if log_prior is not None:
            candidates_KxV += (
                prior_weight * log_prior[jnp.where(beams.prev_actions < 0, num_actions, beams.prev_actions)]
            )
        if max_discrepancy is not None:
            gap_KxV = log_probs_KxV.max(-1, keepdims=True) - log_probs_KxV
            candidates_KxV = jnp.where(gap_KxV > max_discrepancy, -jnp.inf, candidates_KxV)
        score_K, flat_K = jax.lax.top_k(candidates_KxV.reshape(-1), k)
        parent_K, action_K = flat_K // num_actions, (flat_K % num_actions).astype(jnp.int32)
        step_log_prob_K = log_probs_KxV.reshape(-1)[flat_K]
        states_KxS = next_KxVxS.reshape(-1, next_KxVxS.shape[-1])[flat_K]
        if k > 1:  # with one beam the parent is always beam 0
            carry = jax.tree.map(lambda x: jnp.take(x, parent_K, axis=0, mode="clip"), carry)
        beams = beams._replace(
            states=states_KxS,
            carry=carry,
            prev_actions=action_K,
            actions=beams.actions[parent_K].at[:, t].set(action_K),
            history=beams.history[parent_K].at[:, t + 1].set(states_KxS),
            score=score_K,
            log_prob=jnp.where(jnp.isfinite(score_K), beams.log_prob[parent_K] + step_log_prob_K, -jnp.inf),
        )
        return beams, None

    beams, _ = jax.lax.scan(step, init, jnp.arange(horizon))
    return Beams(beams.actions, beams.score, beams.log_prob, beams.history)


@functools.partial(jax.jit, static_argnames=("model", "horizon", "beam_size", "max_discrepancy"))
def plan(
    model,
    params,
    obs_start: jax.Array,
    obs_goal: jax.Array,
    *,
    horizon: int,
    beam_size: int = 1,
    max_discrepancy: float | None = None,
    log_prior: jax.Array | None = None,
    prior_weight: float | jax.Array = 0.0,
) -> Plan:
    """Plan `horizon` actions from o_1 to o_g for each of a batch of trajectories: obs_start, obs_goal [B, *obs_shape].

    model: a planner (PlanningTransformer or baselines.DDN; its fields are the model config), params its variables.
    Callable inside another jit, vmap or scan. See `beam_search` for the search options. A trajectory with a non-finite
    observation or best plan gets valid = False and a score of -inf (see Plan).
    """
    if obs_start.shape != obs_goal.shape or obs_start.ndim < 2:
        raise ValueError(f"obs_start {obs_start.shape} and obs_goal {obs_goal.shape} must both be [B, *obs_shape]")
    check_search(horizon=horizon, beam_size=beam_size, max_discrepancy=max_discrepancy)

    def one(obs_O, goal_O):
        state_S, carry = model.apply(params, obs_O, goal_O, beam_size, horizon, method="plan_start")

        def step_fn(states_KxS, prev_K, index, carry):
            return model.apply(params, states_KxS, prev_K, index, carry, method="plan_step")

        return beam_search(
            step_fn,
            state_S,
            carry,
            horizon=horizon,
            beam_size=beam_size,
            max_discrepancy=max_discrepancy,
            log_prior=log_prior,
            prior_weight=prior_weight,
        )

    beams = jax.vmap(one)(obs_start, obs_goal)
    valid_B = (
        _finite_rows(obs_start)
        & _finite_rows(obs_goal)
        & jnp.isfinite(beams.score[:, 0])
        & jnp.isfinite(beams.log_prob[:, 0])
        & _finite_rows(beams.states[:, 0])
    )
    invalid_Bx1 = ~valid_B[:, None]
    beams = beams._replace(
        score=jnp.where(invalid_Bx1, -jnp.inf, beams.score), log_prob=jnp.where(invalid_Bx1, -jnp.inf, beams.log_prob)
    )
    return Plan(beams.actions[:, 0], beams.score[:, 0], beams.log_prob[:, 0], beams.states[:, 0], beams, valid_B)


def _finite_rows(x_Bx: jax.Array) -> jax.Array:
    """[B] bool: every entry of each row is finite (always, for integer observations such as uint8 images)."""
    if not jnp.issubdtype(x_Bx.dtype, jnp.inexact):
        return jnp.ones(x_Bx.shape[:1], bool)
    return jnp.isfinite(x_Bx).reshape(len(x_Bx), -1).all(-1)


def check_search(*, horizon, beam_size, max_discrepancy=None) -> None:
    """A ValueError naming the argument for a horizon or beam_size that is not an int >= 1, or a max_discrepancy
    that is neither None nor a number >= 0 (checked where it is concrete: plan's is static)."""
    for name, value in (("horizon", horizon), ("beam_size", beam_size)):
        if not isinstance(value, numbers.Integral) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{name} must be an int >= 1, got {value!r}")
    if max_discrepancy is None or isinstance(max_discrepancy, jax.Array):  # off, or a traced bound of beam_search
        return
    number = isinstance(max_discrepancy, numbers.Real) and not isinstance(max_discrepancy, bool)
    if not number or math.isnan(max_discrepancy) or max_discrepancy < 0:
        raise ValueError(f"max_discrepancy must be None (off) or a number of nats >= 0, got {max_discrepancy!r}")


def plan_set(model, params, windows: PlanningSet, *, batch_size: int, devices=None, **options) -> np.ndarray:
    """The best plan [N, T] for every window of a planning set, in batches of `batch_size` sharded over `devices`
    (default: this process's; distributed.sharded_map). `options` are plan's."""

    def best(params, obs_BxNx):
        return plan(model, params, obs_BxNx[:, 0], obs_BxNx[:, -1], horizon=windows.horizon, **options).actions

    return distributed.sharded_map(best, params, windows.obs, batch_size=batch_size, devices=devices)


def transition_log_prior(actions_NxT: np.ndarray, num_actions: int, smoothing: float = 1.0) -> np.ndarray:
    """log P(a_t | a_{t-1}) [V+1, V] from training plans, add-`smoothing` estimates; the last row is P(a_1)."""
    if smoothing <= 0:
        raise ValueError(f"smoothing must be > 0 (a zero count would make a 0-weighted prior NaN), got {smoothing}")
    actions_NxT = np.asarray(actions_NxT)
    counts = np.full((num_actions + 1, num_actions), smoothing, np.float64)
    np.add.at(counts, (np.full(len(actions_NxT), num_actions), actions_NxT[:, 0]), 1)
    np.add.at(counts, (actions_NxT[:, :-1].ravel(), actions_NxT[:, 1:].ravel()), 1)
    return np.log(counts / counts.sum(1, keepdims=True)).astype(np.float32)

