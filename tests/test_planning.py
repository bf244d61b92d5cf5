"""Greedy planning: equals a step-by-step reference that recomputes the whole prefix, one sample or a batch."""

import jax
import jax.numpy as jnp
import numpy as np

from plate_jax.model import PlanningTransformer
from plate_jax.planning import greedy_plan

MODEL = PlanningTransformer(num_actions=6, max_len=4, d_model=16, num_layers=2, num_heads=2, mlp_dim=32, dropout=0.0)


def reference_greedy(params, obs_start, obs_goal, horizon):
    """Python loop, no cache: re-run the transformer on the whole prefix at every step."""
    state = MODEL.apply(params, obs_start[:, None], obs_goal, method=MODEL.encode)  # [B, 1, S]
    states, prev, actions, log_prob = state, jnp.full((len(obs_start), 1), -1), [], 0.0
    for t in range(horizon):
        next_states, logits, _ = MODEL.apply(params, states, prev, method=MODEL.step)
        log_probs = jax.nn.log_softmax(logits[:, t])
        action = log_probs.argmax(-1)
        actions.append(action)
        log_prob = log_prob + jnp.take_along_axis(log_probs, action[:, None], 1)[:, 0]
        states = jnp.concatenate([states, next_states[:, t : t + 1]], 1)
        prev = jnp.concatenate([prev, action[:, None]], 1)
    return jnp.stack(actions, 1), log_prob, states


def test_greedy_plan_equals_the_reference():
    obs = jax.random.normal(jax.random.key(0), (5, 4, 8))
    params = MODEL.init(jax.random.key(1), jnp.zeros((1, 4, 8)), jnp.zeros((1, 3), jnp.int32))
    plan = greedy_plan(MODEL, params, obs[:, 0], obs[:, -1], horizon=3)
    actions, log_prob, states = reference_greedy(params, obs[:, 0], obs[:, -1], 3)
    np.testing.assert_array_equal(plan.actions, actions)
    np.testing.assert_allclose(plan.log_prob, log_prob, rtol=1e-5)
    np.testing.assert_allclose(plan.states, states, atol=1e-5)
    alone = greedy_plan(MODEL, params, obs[2:3, 0], obs[2:3, -1], horizon=3)
    np.testing.assert_array_equal(alone.actions[0], plan.actions[2])
    assert len(set(map(tuple, np.asarray(plan.actions).tolist()))) > 1  # not a constant plan
