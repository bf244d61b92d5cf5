"""Planning with a trained PlanningTransformer: pure functions, jit- and vmap-able.

The search is written for one trajectory and vmapped over the batch. Each step feeds the predicted next state and the
chosen action back in (the paper's Algorithm 1), one token at a time through the key-value cache.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from plate_jax.model import PlanningTransformer, init_cache


class Plan(NamedTuple):
    actions: jax.Array  # [B, T] int32
    log_prob: jax.Array  # [B] sum of the chosen actions' log-probabilities
    states: jax.Array  # [B, T+1, S]: s_1 = f(o_1, o_g), then the predicted s_hat_2..s_hat_{T+1}


@functools.partial(jax.jit, static_argnames=("model", "horizon"))
def greedy_plan(model: PlanningTransformer, params, obs_start, obs_goal, *, horizon: int) -> Plan:
    """The most likely action at each step, given the plan so far. obs_start, obs_goal: [B, *obs_shape]."""
    if horizon > model.max_len:
        raise ValueError(f"horizon {horizon} exceeds the model's max_len {model.max_len}")

    def one(obs_O, goal_O):
        state_1xS = model.apply(params, obs_O[None, None], goal_O[None], method=model.encode)[:, 0]

        def step(carry, index):
            state_1xS, prev_1, cache = carry
            next_1x1xS, logits_1x1xV, cache = model.apply(
                params, state_1xS[:, None], prev_1[:, None], index=index, cache=cache, method=model.step
            )
            log_probs_V = jax.nn.log_softmax(logits_1x1xV[0, 0])
            action = jnp.argmax(log_probs_V).astype(jnp.int32)
            return (next_1x1xS[:, 0], action[None], cache), (action, log_probs_V[action], next_1x1xS[0, 0])

        carry = (state_1xS, jnp.full((1,), -1, jnp.int32), init_cache(model, 1))
        _, (actions_T, log_probs_T, states_TxS) = jax.lax.scan(step, carry, jnp.arange(horizon))
        return Plan(actions_T, log_probs_T.sum(), jnp.concatenate([state_1xS, states_TxS]))

    return jax.vmap(one)(obs_start, obs_goal)
