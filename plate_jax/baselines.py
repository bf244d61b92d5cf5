"""Baselines for Table I: random, retrieval, the most frequent training T-gram, and a DDN-style planner.

The feature-free ones map (train, test) PlanningSets to plans [N_test, T]. DDN is a model: trained by the same loop
as PlaTe (config.model.kind = "ddn") and planned by the same beam search.
"""

from __future__ import annotations

import collections

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from plate_jax.data.pipeline import PlanningSet
from plate_jax.model import make_encoder


def random_plans(train: PlanningSet, test: PlanningSet, *, seed: int = 0) -> np.ndarray:
    """Uniform over the vocabulary at every step."""
    return np.random.default_rng(seed).integers(0, train.num_actions, test.actions.shape).astype(np.int32)


def retrieval_plans(train: PlanningSet, test: PlanningSet, *, chunk: int = 1024) -> np.ndarray:
    """The plan of the training window nearest (L2) on concat(o_1, o_g): DDN's retrieval baseline "RB"."""

    def endpoints(data: PlanningSet) -> np.ndarray:
        return data.obs[:, [0, -1]].reshape(len(data), -1).astype(np.float32)

    x_train = endpoints(train)
    norms_train = (x_train.astype(np.float64) ** 2).sum(1)
    nearest = []
    for start in range(0, len(test), chunk):
        x = endpoints(test.subset(np.arange(start, min(start + chunk, len(test)))))
        nearest.append((norms_train[None] - 2.0 * (x @ x_train.T)).argmin(1))  # |x|^2 is the same for every row
    return train.actions[np.concatenate(nearest)]


def most_frequent_plans(train: PlanningSet, test: PlanningSet, *, by_task: bool = False) -> np.ndarray:
    """The most frequent training plan (ties: the first seen); by_task: of the test sample's true task (an oracle:
    the planners never see the task), falling back to the overall one for a task without training plans."""

    def most_common(rows: np.ndarray) -> np.ndarray:
        return np.asarray(collections.Counter(map(tuple, rows.tolist())).most_common(1)[0][0], np.int32)

    overall = most_common(train.actions)
    if not by_task:
        return np.tile(overall, (len(test), 1))
    per_task = {task: most_common(train.actions[train.task == task]) for task in np.unique(train.task)}
    return np.stack([per_task.get(task, overall) for task in test.task.tolist()])


class DDN(nn.Module):
    """A DDN-style planner (Chang et al., ECCV 2020): an MLP policy pi(a_t | s_t, s_g) and an MLP dynamics model
    s_{t+1} = T(s_t, a_t) on PlaTe's encoder; teacher-forced with PlaTe's loss, planned by PlaTe's beam search."""

    num_actions: int
    state_dim: int = 32
    encoder_hidden: int = 64
    encoder: str = "mlp"
    hidden: int = 256

    def setup(self):
        self.state_encoder = make_encoder(self.encoder, self.encoder_hidden, self.state_dim)
        self.policy = _MLP((self.hidden, self.hidden, self.num_actions))
        self.dynamics = _MLP((self.hidden, self.hidden, self.state_dim))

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


class _MLP(nn.Module):
    features: tuple[int, ...]

    @nn.compact
    def __call__(self, x):
        for width in self.features[:-1]:
            x = nn.relu(nn.Dense(width)(x))
        return nn.Dense(self.features[-1])(x)
