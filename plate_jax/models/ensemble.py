"""Several seeds of one planner planned as one: at every step of the beam search the members' action
log-probabilities are averaged, so each trajectory gets a single plan from all of them.

Ensemble follows the planning interface (planning.py) through `apply`, with the members' parameters stacked on a
leading seed axis E, as training.train_and_evaluate keeps them. A beam's state is the members' states side by side
[E * S] and its carry theirs with the beam axis first, so the search gathers them as it does one model's.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp


@dataclasses.dataclass(frozen=True)
class Ensemble:
    member: object  # a planner of plate_jax.models (PlanningTransformer or DDN)

    def apply(self, variables, *args, method: str):
        """plan_start or plan_step of the ensemble; variables["params"] has the seed axis E first."""
        return {"plan_start": self._plan_start, "plan_step": self._plan_step}[method](variables["params"], *args)

    def _plan_start(self, params, obs_O, goal_O, num_beams: int, horizon: int):
        def one(p):
            return self.member.apply({"params": p}, obs_O, goal_O, num_beams, horizon, method="plan_start")

        states_ExS, carry = jax.vmap(one)(params)
        return states_ExS.reshape(-1), jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), carry)

    def _plan_step(self, params, states_KxES, prev_actions_K, index, carry):
        k = len(states_KxES)
        states_ExKxS = jnp.swapaxes(states_KxES.reshape(k, -1, self.member.state_dim), 0, 1)

        def one(p, states_KxS, carry):
            return self.member.apply({"params": p}, states_KxS, prev_actions_K, index, carry, method="plan_step")

        member_carry = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), carry)
        logits_ExKxV, next_ExKxVxS, member_carry = jax.vmap(one)(params, states_ExKxS, member_carry)
        log_probs_KxV = jax.nn.log_softmax(logits_ExKxV.astype(jnp.float32)).mean(0)
        e, _, v, s = next_ExKxVxS.shape
        next_KxVxES = next_ExKxVxS.transpose(1, 2, 0, 3).reshape(k, v, e * s)
        return log_probs_KxV, next_KxVxES, jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), member_carry)
