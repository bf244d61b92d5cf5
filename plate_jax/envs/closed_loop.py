"""Closed-loop reaching: render the start and goal images, plan, execute in the simulator, judge by the 5 cm rule.

`run` is one jitted function over all episodes (vmapped): the proof that planning composes with other JAX code.
With replan (MPC) it renders the current image after every step and plans the remaining steps again, executing the
first action of each plan. A planner is a hashable callable planner(params, images, goal_images, horizon) -> actions
[B, horizon]; its params are traced arguments, so new parameters do not recompile.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from plate_jax.envs import reacher, render
from plate_jax.planning import plan

Planner = Callable[[object, jax.Array, jax.Array, int], jax.Array]


@dataclasses.dataclass(frozen=True)
class BeamPlanner:
    """A trained planner (PlanningTransformer or DDN) with beam search; params are its variables."""

    model: object
    beam_size: int = 1

    def __call__(self, params, images_BxYxXx3, goals_BxYxXx3, horizon: int) -> jax.Array:
        return plan(
            self.model, params, images_BxYxXx3, goals_BxYxXx3, horizon=horizon, beam_size=self.beam_size
        ).actions


@dataclasses.dataclass(frozen=True)
class RetrievalPlanner:
    """The plan of the training window nearest (L2 on pixels) on (o_1, o_g); params: (endpoints [N, 2, Y, X, 3]
    uint8, actions [N, T])."""

    def __call__(self, params, images_BxYxXx3, goals_BxYxXx3, horizon: int) -> jax.Array:
        endpoints, actions = params
        x_train = endpoints.reshape(len(endpoints), -1).astype(jnp.float32)
        x = jnp.stack([images_BxYxXx3, goals_BxYxXx3], 1).reshape(len(images_BxYxXx3), -1).astype(jnp.float32)
        nearest = ((x_train**2).sum(1)[None] - 2 * x @ x_train.T).argmin(1)
        return actions[nearest][:, :horizon]


@dataclasses.dataclass(frozen=True)
class ReadoutPlanner:
    """A read-out of the T actions from (o_1, o_g) (readouts.Readout, its params), open loop only: it reads out
    the plan of its trained horizon."""

    def __call__(self, readout, images_BxYxXx3, goals_BxYxXx3, horizon: int) -> jax.Array:
        if horizon != readout.horizon:
            raise ValueError(f"a read-out plans its trained horizon {readout.horizon}, not {horizon} (no replanning)")
        return readout.scores(images_BxYxXx3, goals_BxYxXx3).argmax(-1)


@dataclasses.dataclass(frozen=True)
class RandomPlanner:
    """Uniform over the 7 actions; params: a PRNG key."""

    def __call__(self, key, images_BxYxXx3, goals_BxYxXx3, horizon: int) -> jax.Array:
        key = jax.random.fold_in(key, horizon)
        return jax.random.randint(key, (len(images_BxYxXx3), horizon), 0, len(reacher.ACTIONS))


@dataclasses.dataclass(frozen=True)
class NonePlanner:
    """Always None: never moves (a sanity check: 0% unless the start is already within 5 cm)."""

    def __call__(self, params, images_BxYxXx3, goals_BxYxXx3, horizon: int) -> jax.Array:
        return jnp.zeros((len(images_BxYxXx3), horizon), jnp.int32)


def episode_images(episodes: reacher.Episode, appearances: render.Appearance, key, size: int):
    """The start image (fingertip at the start) and the goal image (fingertip at the block) of every episode."""
    keys = jax.random.split(key, (len(episodes.start), 2))
    starts = render.render_many(episodes.start, episodes.block, appearances, keys[:, 0], size)
    return starts, render.render_many(episodes.block, episodes.block, appearances, keys[:, 1], size)


def execute(env: reacher.ReacherConfig, start_Ex3, actions_ExT, key) -> jax.Array:
    """Fingertip positions [E, T+1, 3] while executing fixed plans with the execution noise."""
    keys = jax.random.split(key, actions_ExT.shape)

    def one(start, actions, keys):
        _, path = jax.lax.scan(lambda p, ak: (reacher.step(env, p, *ak),) * 2, start, (actions, keys))
        return jnp.concatenate([start[None], path])

    return jax.vmap(one)(start_Ex3, actions_ExT, keys)


@functools.partial(jax.jit, static_argnames=("env", "planner", "horizon", "size", "replan"))
def run(
    env: reacher.ReacherConfig,
    planner: Planner,
    params,
    episodes: reacher.Episode,
    appearances: render.Appearance,
    key,
    *,
    horizon: int,
    size: int,
    replan: bool = False,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Executed actions [E, T], fingertip positions [E, T+1, 3] and success [E] of a planner on the episodes, open
    loop or replanning after each step."""
    image_key, step_key, replan_key = jax.random.split(key, 3)
    start_images, goal_images = episode_images(episodes, appearances, image_key, size)
    if not replan:
        actions = planner(params, start_images, goal_images, horizon)
        positions = execute(env, episodes.start, actions, step_key)
    else:
        position, images, taken, positions = episodes.start, start_images, [], [episodes.start]
        for t in range(horizon):  # unrolled: each remaining horizon is a static shape
            action = planner(params, images, goal_images, horizon - t)[:, 0]
            position = jax.vmap(lambda p, a, k: reacher.step(env, p, a, k))(
                position, action, jax.random.split(jax.random.fold_in(step_key, t), len(action))
            )
            if t + 1 < horizon:  # the image the next plan starts from
                keys = jax.random.split(jax.random.fold_in(replan_key, t), len(action))
                images = render.render_many(position, episodes.block, appearances, keys, size)
            taken.append(action)
            positions.append(position)
        actions, positions = jnp.stack(taken, 1), jnp.stack(positions, 1)
    return actions, positions, jax.vmap(lambda p, b: reacher.success(env, p, b))(positions[:, -1], episodes.block)


def greedy_success(
    env: reacher.ReacherConfig, model, variables, episodes, appearances, key, *, horizon: int, size: int
) -> float:
    """The share of the episodes that `model`'s greedy plans reach, executed open loop (Table II's greedy row)."""
    outcome = run(env, BeamPlanner(model), variables, episodes, appearances, key, horizon=horizon, size=size)
    return float(np.mean(np.asarray(outcome[2])))


@functools.partial(jax.jit, static_argnames=("env", "horizon"))
def expert(env: reacher.ReacherConfig, episodes: reacher.Episode, key, *, horizon: int):
    """The expert in closed loop on the true state, as `run` returns (a sanity check: about 100%)."""
    keys = jax.random.split(key, (len(episodes.start), horizon))

    def one(start, block, keys):
        def body(position, k):
            action = reacher.expert_action(env, position, block)
            moved = reacher.step(env, position, action, k)
            return moved, (action, moved)

        final, (actions, path) = jax.lax.scan(body, start, keys)
        return actions, jnp.concatenate([start[None], path]), reacher.success(env, final, block)

    return jax.vmap(one)(episodes.start, episodes.block, keys)


@functools.partial(jax.jit, static_argnames=("env", "horizon"))
def random_success(env: reacher.ReacherConfig, episodes: reacher.Episode, *, horizon: int) -> jax.Array:
    """[E]: the share of all 7^T plans that succeed on each episode without execution noise, which is what a
    uniformly random planner's success converges to (an exact check of the Random row)."""
    plans = jnp.array(list(itertools.product(range(len(reacher.ACTIONS)), repeat=horizon)), jnp.int32)

    def one(start, block):
        ends = jax.vmap(lambda actions: reacher.path(env, start, actions)[-1])(plans)
        return jax.vmap(lambda end: reacher.success(env, end, block))(ends).mean()

    return jax.vmap(one)(episodes.start, episodes.block)
