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
    action_mask: jax.Array | None = None,
) -> Beams:
    """Beam search for one trajectory. step_fn(states_KxS, prev_actions_K, index, carry) -> (logits_KxV,
    next_states_KxVxS, carry) scores the next action of each beam; `carry` (any pytree, leading axis K) is gathered
    along with the beams.

    max_discrepancy: prune a candidate whose log-probability is more than this below its beam's best at that step (the
    paper's discrepancy constraint; None: off). log_prior [V+1, V]: log P(a_t | a_{t-1}), the last row for t = 1,
    added to the score with prior_weight. action_mask [V] bool: only these actions are planned, the model's
    probabilities renormalised over them (task-constrained search; at least one must be True).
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
        logits_KxV = logits_KxV.astype(jnp.float32)
        if action_mask is not None:
            logits_KxV = jnp.where(action_mask, logits_KxV, -jnp.inf)
        log_probs_KxV = jax.nn.log_softmax(logits_KxV)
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


@functools.partial(jax.jit, static_argnames=("model", "horizon", "beam_size", "max_discrepancy", "task_top_k"))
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
    action_mask: jax.Array | None = None,
    task_log_probs: jax.Array | None = None,
    task_actions: jax.Array | None = None,
    task_top_k: int = 1,
) -> Plan:
    """Plan `horizon` actions from o_1 to o_g for each of a batch of trajectories: obs_start, obs_goal [B, *obs_shape].

    model: a planner (PlanningTransformer or baselines.DDN; its fields are the model config), params its variables.
    Callable inside another jit, vmap or scan. See `beam_search` for the search options; action_mask [B, V] bool
    restricts each trajectory's actions. A trajectory with a non-finite observation or best plan gets valid = False
    and a score of -inf (see Plan).

    Task-aware search: task_log_probs [B, C], a task classifier's log-probabilities, and task_actions [C, V] bool,
    the actions of each task. The search runs once for each of the task_top_k likeliest tasks, with the actions
    outside that task masked, and a plan scores log sum_c p(c) p(plan | c) over those tasks (p(plan | c) the model's
    probabilities renormalised over task c's actions): task_top_k = 1 is the hard constraint, more the soft form.
    score and log_prob of the beams are then these marginals (score with the prior added).
    """
    if obs_start.shape != obs_goal.shape or obs_start.ndim < 2:
        raise ValueError(f"obs_start {obs_start.shape} and obs_goal {obs_goal.shape} must both be [B, *obs_shape]")
    check_search(horizon=horizon, beam_size=beam_size, max_discrepancy=max_discrepancy)
    if (task_log_probs is None) != (task_actions is None):
        raise ValueError("task_log_probs and task_actions go together: give both or neither")
    if task_log_probs is not None and not 1 <= task_top_k <= task_log_probs.shape[-1]:
        raise ValueError(f"task_top_k must be in [1, {task_log_probs.shape[-1]}] (the tasks), got {task_top_k}")
    if task_log_probs is not None and action_mask is not None:
        raise ValueError("give action_mask or the task options, not both")

    def one(obs_O, goal_O, mask_V):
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
            action_mask=mask_V,
        )

    if task_log_probs is None:
        beams = jax.vmap(one, in_axes=(0, 0, None if action_mask is None else 0))(obs_start, obs_goal, action_mask)
    else:

        def over_tasks(obs_O, goal_O, task_log_probs_C):
            top_log_probs_k, top_tasks_k = jax.lax.top_k(task_log_probs_C, task_top_k)
            masks_kxV = task_actions[top_tasks_k]
            per_task = jax.vmap(one, in_axes=(None, None, 0))(obs_O, goal_O, masks_kxV)
            return merge_task_beams(per_task, top_log_probs_k, beam_size)

        beams = jax.vmap(over_tasks)(obs_start, obs_goal, task_log_probs)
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


def merge_task_beams(per_task: Beams, task_log_probs_k: jax.Array, beam_size: int) -> Beams:
    """The K best plans of k task-constrained searches (Beams [k, K, ...]) by their marginal over the tasks:
    log sum_c p(c) p(plan | c), a plan found under several tasks counted once with their terms summed."""
    k, kk = per_task.score.shape
    actions_MxT = per_task.actions.reshape(k * kk, -1)
    flat = lambda x: x.reshape(k * kk, *x.shape[2:])  # noqa: E731
    score_M = flat(per_task.score + task_log_probs_k[:, None])
    log_prob_M = flat(per_task.log_prob + task_log_probs_k[:, None])
    alive_M = jnp.isfinite(score_M)
    same_MxM = (actions_MxT[:, None] == actions_MxT[None]).all(-1) & alive_M[:, None] & alive_M[None]
    first_M = ~jnp.tril(same_MxM, -1).any(1)  # no earlier copy of the same plan

    def summed(x_M):
        return jax.nn.logsumexp(jnp.where(same_MxM, x_M[None], -jnp.inf), axis=1)

    score_M = jnp.where(alive_M & first_M, summed(score_M), -jnp.inf)
    log_prob_M = jnp.where(alive_M & first_M, summed(log_prob_M), -jnp.inf)
    score_K, best_K = jax.lax.top_k(score_M, beam_size)
    return Beams(actions_MxT[best_K], score_K, log_prob_M[best_K], flat(per_task.states)[best_K])


@functools.partial(jax.jit, static_argnames=("model",))
def plan_log_prob(model, params, obs_start: jax.Array, obs_goal: jax.Array, actions_BxT: jax.Array) -> jax.Array:
    """log p(a_1..a_T | o_1, o_g) [B] of given plans under the model as the search scores them, exactly: each step is
    fed the given previous action and the state the model predicted for it (teacher forced on the plan)."""
    horizon = actions_BxT.shape[1]

    def one(obs_O, goal_O, actions_T):
        state_S, carry = model.apply(params, obs_O, goal_O, 1, horizon, method="plan_start")

        def step(loop, t):
            states_1xS, prev_1, carry, total = loop
            logits_1xV, next_1xVxS, carry = model.apply(params, states_1xS, prev_1, t, carry, method="plan_step")
            action = actions_T[t]
            total += jax.nn.log_softmax(logits_1xV[0].astype(jnp.float32))[action]
            return (next_1xVxS[:, action], action[None], carry, total), None

        init = (state_S[None], jnp.full((1,), -1, jnp.int32), carry, jnp.float32(0))
        (_, _, _, total), _ = jax.lax.scan(step, init, jnp.arange(horizon))
        return total

    return jax.vmap(one)(obs_start, obs_goal, jnp.asarray(actions_BxT, jnp.int32))


@jax.jit
def viterbi(log_unary_BxTxV: jax.Array, log_prior: jax.Array, prior_weight: float | jax.Array = 1.0):
    """The exact best plan of a first-order scorer, sum_t unary_t(a_t) + prior_weight * log P(a_t | a_{t-1}) (the
    prior's last row for t = 1, as in beam_search): log_unary [B, T, V], log_prior [V+1, V]. Returns the plans
    [B, T] int32 and their scores [B]."""
    v = log_unary_BxTxV.shape[-1]
    if log_prior.shape != (v + 1, v):
        raise ValueError(f"log_prior must be [V+1, V] = {(v + 1, v)}, got {log_prior.shape}")
    transition_VxV = prior_weight * log_prior[:v]

    def one(unary_TxV):
        best_V = unary_TxV[0] + prior_weight * log_prior[v]

        def forward(best_V, unary_V):
            through_VxV = best_V[:, None] + transition_VxV  # [previous, next]
            return through_VxV.max(0) + unary_V, through_VxV.argmax(0)

        best_V, parents_TxV = jax.lax.scan(forward, best_V, unary_TxV[1:])

        def backward(action, parents_V):
            return parents_V[action], action

        last = jnp.argmax(best_V)
        first, rest = jax.lax.scan(backward, last, parents_TxV, reverse=True)
        return jnp.concatenate([first[None], rest]).astype(jnp.int32), best_V[last]

    return jax.vmap(one)(log_unary_BxTxV)


@functools.partial(jax.jit, static_argnames=("beam_size",))
def first_order_beams(log_unary_BxTxV: jax.Array, log_prior: jax.Array, prior_weight, *, beam_size: int) -> Beams:
    """beam_search on the first-order scorer that viterbi decodes exactly (log-probability unary terms [B, T, V]
    and the weighted prior), for every row: Beams [B, K, ...]."""

    def one(unary_TxV):
        return beam_search(unary_step_fn(unary_TxV), jnp.zeros(1), None, horizon=unary_TxV.shape[0],
                           beam_size=beam_size, log_prior=log_prior, prior_weight=prior_weight)  # fmt: skip

    return jax.vmap(one)(log_unary_BxTxV)


def unary_step_fn(log_unary_TxV: jax.Array) -> StepFn:
    """beam_search's step function for a first-order scorer's unary terms [T, V] (no state, no carry), so that beam
    search and viterbi run on the same scores: unary terms that are log-probabilities over V at each position (which
    the search's log-softmax leaves as they are)."""

    def step_fn(states_KxS, prev_K, index, carry):
        k, v = len(prev_K), log_unary_TxV.shape[-1]
        return jnp.broadcast_to(log_unary_TxV[index], (k, v)), jnp.zeros((k, v, 1)), carry

    return step_fn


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


def plan_set(
    model, params, windows: PlanningSet, *, batch_size: int, devices=None, per_window=None, beams=False, **options
):
    """The best plan [N, T] for every window of a planning set (with beams=True, all K beams as numpy Beams
    [N, K, ...]), in batches of `batch_size` sharded over `devices` (default: this process's;
    distributed.sharded_map). `options` are plan's; per_window holds plan options with one row per window
    (task_log_probs [N, C], action_mask [N, V]), batched with the observations."""

    def search(params, batch):
        obs_BxNx, rows = batch["obs"], {key: value for key, value in batch.items() if key != "obs"}
        result = plan(model, params, obs_BxNx[:, 0], obs_BxNx[:, -1], horizon=windows.horizon, **rows, **options)
        return result.beams if beams else result.actions

    batched = {"obs": windows.obs, **(per_window or {})}
    return distributed.sharded_map(search, params, batched, batch_size=batch_size, devices=devices)


def plan_set_log_prob(model, params, windows: PlanningSet, *, batch_size: int, devices=None) -> np.ndarray:
    """plan_log_prob [N] of every window's true plan (windows.actions), batched as plan_set."""

    def score(params, batch):
        return plan_log_prob(model, params, batch["obs"][:, 0], batch["obs"][:, -1], batch["actions"])

    batched = {"obs": windows.obs, "actions": windows.actions}
    return distributed.sharded_map(score, params, batched, batch_size=batch_size, devices=devices)


def transition_log_prior(actions_NxT: np.ndarray, num_actions: int, smoothing: float = 1.0) -> np.ndarray:
    """log P(a_t | a_{t-1}) [V+1, V] from training plans, add-`smoothing` estimates; the last row is P(a_1)."""
    if smoothing <= 0:
        raise ValueError(f"smoothing must be > 0 (a zero count would make a 0-weighted prior NaN), got {smoothing}")
    actions_NxT = np.asarray(actions_NxT)
    counts = np.full((num_actions + 1, num_actions), smoothing, np.float64)
    np.add.at(counts, (np.full(len(actions_NxT), num_actions), actions_NxT[:, 0]), 1)
    np.add.at(counts, (actions_NxT[:, :-1].ravel(), actions_NxT[:, 1:].ravel()), 1)
    return np.log(counts / counts.sum(1, keepdims=True)).astype(np.float32)
