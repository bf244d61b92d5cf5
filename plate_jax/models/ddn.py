"""A DDN-style planner (Chang et al., ECCV 2020), the paper's learned baseline: an MLP policy pi(a_t | s_t, s_g) and
an MLP dynamics model s_{t+1} = T(s_t, a_t) on PlaTe's encoder, teacher-forced with PlaTe's loss and planned by
PlaTe's beam search."""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from plate_jax.models.encoders import EncoderConfig, make_encoder


class DDN(nn.Module):
    num_actions: int
    encoder: EncoderConfig = EncoderConfig()
    hidden: int = 256  # F of the policy and dynamics MLPs (two hidden layers each)

    @property
    def state_dim(self) -> int:
        return self.encoder.state_dim

    def setup(self):
        self.state_encoder = make_encoder(self.encoder)
        self.policy = MLP((self.hidden, self.hidden, self.num_actions))
        self.dynamics = MLP((self.hidden, self.hidden, self.state_dim))

    def __call__(self, obs_BxNxO: jax.Array, actions_BxT: jax.Array, *, deterministic: bool = True):
        """Teacher-forced: states s_1..s_{T+1} [B, T+1, S], T(s_t, a_t) [B, T, S], policy logits [B, T, V]."""
        del deterministic  # no dropout
        states_BxNxS = self.state_encoder(obs_BxNxO, obs_BxNxO[:, -1])
        current_BxTxS = states_BxNxS[:, :-1]
        goal_BxTxS = jnp.broadcast_to(states_BxNxS[:, -1:], current_BxTxS.shape)
        logits_BxTxV = self.policy(jnp.concatenate([current_BxTxS, goal_BxTxS], -1))
        next_BxTxS = self.dynamics(jnp.concatenate([current_BxTxS, jax.nn.one_hot(actions_BxT, self.num_actions)], -1))
        return states_BxNxS, next_BxTxS, logits_BxTxV

    def plan_start(self, obs_O, goal_O, num_beams: int, horizon: int):
        """The planning interface (planning.py): s_1 = f(o_1, o_g); the carry is the goal state s_g = f(o_g, o_g)."""
        del horizon  # any horizon
        states_2xS = self.state_encoder(jnp.stack([obs_O, goal_O])[None], goal_O[None])[0]
        return states_2xS[0], jnp.broadcast_to(states_2xS[1], (num_beams, self.state_dim))

    def plan_step(self, states_KxS, prev_actions_K, index, goal_KxS):
        """The policy's logits and T(s_t, a) for every action a."""
        del prev_actions_K, index  # Markov in the state
        k, v = len(states_KxS), self.num_actions
        logits_KxV = self.policy(jnp.concatenate([states_KxS, goal_KxS], -1))
        pairs = jnp.concatenate([jnp.broadcast_to(states_KxS[:, None], (k, v, self.state_dim)),
                                 jnp.broadcast_to(jnp.eye(v), (k, v, v))], -1)  # fmt: skip
        return logits_KxV, self.dynamics(pairs), goal_KxS


class MLP(nn.Module):
    """Dense layers of the given widths, ReLU between them."""

    features: tuple[int, ...]

    @nn.compact
    def __call__(self, x):
        for width in self.features[:-1]:
            x = nn.relu(nn.Dense(width)(x))
        return nn.Dense(self.features[-1])(x)
