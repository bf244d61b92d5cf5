"""Simulated UR5 reaching (the paper's Table II) in pure JAX: kinematics, step, expert, demonstrations, episodes.

The fingertip moves in SenseAct's UR5 Reacher box (x in [-0.2, 0.2], y in [-0.3, 0.4], z in [0.5, 1.0] m); each of
the 6 move actions shifts it `step_size` along one axis, with Gaussian execution noise, and a move into a wall is
clipped; None stays. A UR5-like arm with the CB3's link lengths is posed by inverse kinematics for every fingertip
position, so the images show an arm. Every function is pure in a PRNG key and the state, and vmaps over episodes.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

ACTIONS = ("None", "Up", "Down", "Left", "Right", "Forward", "Backward")
# numpy, not jnp: importing the package must not start a JAX backend (jax.distributed.initialize comes first).
DIRECTIONS_7x3 = np.array([[0, 0, 0], [0, 0, 1], [0, 0, -1], [-1, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0]], np.float32)

# UR5 (CB3) DH lengths, m: shoulder height d1, upper arm a2, forearm a3; the wrist (d5 + d6) is a vertical tool.
D1, A2, A3, TOOL = 0.089159, 0.425, 0.39225, 0.09465 + 0.0823
# The arm stands on a pedestal under the middle of the box, shoulder at z = 0.5 m, so all of the box is in reach.
BASE = (0.0, 0.05, 0.5 - D1)


@dataclasses.dataclass(frozen=True)
class ReacherConfig:
    low: tuple[float, float, float] = (-0.2, -0.3, 0.5)  # the box, m (SenseAct's UR5 Reacher)
    high: tuple[float, float, float] = (0.2, 0.4, 1.0)
    step_size: float = 0.025  # m per move action
    noise: float = 0.002  # std of the execution noise per axis of a move, m
    success_radius: float = 0.05  # success: the fingertip ends within this of the block
    max_demo_steps: int = 48  # a demonstration's step budget (the expert needs about 21 steps)


class Demonstration(NamedTuple):
    positions: jax.Array  # [max_demo_steps + 1, 3] fingertip positions; constant after the block is reached
    actions: jax.Array  # [max_demo_steps] int32; None (0) after the block is reached
    length: jax.Array  # [] int32: the number of expert moves
    block: jax.Array  # [3]


class Episode(NamedTuple):
    start: jax.Array  # [3] the fingertip at the start
    block: jax.Array  # [3] the block, where the goal image shows the fingertip
    moves: jax.Array  # [T] int32: the random moves that lead from start to block (one reference plan)


def step(config: ReacherConfig, position_3: jax.Array, action: jax.Array, key: jax.Array) -> jax.Array:
    """The fingertip after one action: a move of step_size plus noise, clipped to the box; None stays put."""
    move = jnp.asarray(DIRECTIONS_7x3)[action] * config.step_size
    noise = jnp.where(action == 0, 0.0, config.noise) * jax.random.normal(key, (3,))
    return jnp.clip(position_3 + move + noise, jnp.array(config.low), jnp.array(config.high))


def expert_action(config: ReacherConfig, position_3: jax.Array, block_3: jax.Array) -> jax.Array:
    """Move along the axis farthest from the block; None once every axis is within half a step."""
    diff = block_3 - position_3
    axis = jnp.argmax(jnp.abs(diff))
    toward = jnp.array([[3, 4], [6, 5], [2, 1]], jnp.int32)[axis, (diff[axis] > 0).astype(jnp.int32)]  # x, y, z
    return jnp.where(jnp.abs(diff[axis]) > config.step_size / 2, toward, 0)


def sample_position(config: ReacherConfig, key: jax.Array) -> jax.Array:
    return jax.random.uniform(key, (3,), minval=jnp.array(config.low), maxval=jnp.array(config.high))


def demonstration(config: ReacherConfig, key: jax.Array) -> Demonstration:
    """The expert reaching a random block from a random start, closed loop under the execution noise."""
    start_key, block_key, noise_key = jax.random.split(key, 3)
    block = sample_position(config, block_key)

    def one(position, key):
        action = expert_action(config, position, block)
        return step(config, position, action, key), (position, action)

    keys = jax.random.split(noise_key, config.max_demo_steps)
    last, (positions, actions) = jax.lax.scan(one, sample_position(config, start_key), keys)
    return Demonstration(jnp.concatenate([positions, last[None]]), actions, (actions > 0).sum(), block)


def episode(config: ReacherConfig, key: jax.Array, horizon: int, tries: int = 64) -> Episode:
    """An evaluation episode: a random start, and the block where `horizon` random moves (noise-free) lead, drawn
    again until no move undoes another or hits a wall (the block is `horizon` moves away, as the expert's T-step
    windows are) and the block is at least success_radius from the start (so standing still never succeeds)."""
    start_key, moves_key = jax.random.split(key)
    start = sample_position(config, start_key)
    candidates = jax.random.randint(moves_key, (tries, horizon), 1, len(ACTIONS))
    blocks = jax.vmap(lambda moves: path(config, start, moves)[-1])(candidates)
    needs_every_move = jnp.abs(blocks - start).sum(1) > horizon * config.step_size - 1e-5
    far_enough = jnp.linalg.norm(blocks - start, axis=1) >= config.success_radius
    first = jnp.argmax(needs_every_move & far_enough)
    return Episode(start, blocks[first], candidates[first])


def path(config: ReacherConfig, start_3: jax.Array, actions_T: jax.Array) -> jax.Array:
    """[T, 3]: the fingertip after each action, without execution noise."""
    exact = dataclasses.replace(config, noise=0.0)
    key = jax.random.key(0)  # unused without noise
    return jax.lax.scan(lambda p, a: (step(exact, p, a, key),) * 2, start_3, actions_T)[1]


def success(config: ReacherConfig, position_3: jax.Array, block_3: jax.Array) -> jax.Array:
    return jnp.linalg.norm(position_3 - block_3) < config.success_radius


def arm_points(tip_3: jax.Array) -> jax.Array:
    """[5, 3]: base, shoulder, elbow, wrist and fingertip of the arm posed (elbow up) with its tool at `tip_3`."""
    shoulder = jnp.array(BASE) + jnp.array([0.0, 0.0, D1])
    wrist = tip_3 + jnp.array([0.0, 0.0, TOOL])
    d = wrist - shoulder
    radial = jnp.hypot(d[0], d[1])
    yaw = jnp.arctan2(d[1], d[0])
    reach = jnp.clip(jnp.hypot(radial, d[2]), abs(A2 - A3) + 1e-3, A2 + A3 - 1e-3)
    lift = jnp.arctan2(d[2], radial) + jnp.arccos((A2**2 + reach**2 - A3**2) / (2 * A2 * reach))
    out = jnp.array([jnp.cos(yaw), jnp.sin(yaw), 0.0])
    elbow = shoulder + A2 * (jnp.cos(lift) * out + jnp.sin(lift) * jnp.array([0.0, 0.0, 1.0]))
    return jnp.stack([jnp.array(BASE), shoulder, elbow, wrist, tip_3])
