"""The simulated UR5 reacher: moves, walls, the expert, episodes and the arm's inverse kinematics."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from plate_jax.envs import reacher

CONFIG = reacher.ReacherConfig()
EXACT = dataclasses.replace(CONFIG, noise=0.0)
KEY = jax.random.key(0)


def test_each_action_moves_one_step_along_its_axis_and_walls_clip():
    centre = jnp.array([0.0, 0.05, 0.75])
    expected = {0: (0, 0, 0), 1: (0, 0, 1), 2: (0, 0, -1), 3: (-1, 0, 0), 4: (1, 0, 0), 5: (0, 1, 0), 6: (0, -1, 0)}
    for action, direction in expected.items():
        moved = reacher.step(EXACT, centre, action, KEY)
        np.testing.assert_allclose(
            moved - centre, 0.025 * np.array(direction), atol=1e-7, err_msg=reacher.ACTIONS[action]
        )
    corner = jnp.array(CONFIG.high)
    np.testing.assert_allclose(reacher.step(EXACT, corner, 1, KEY), corner)  # Up at the ceiling stays
    noisy = jax.vmap(lambda k: reacher.step(CONFIG, centre, 1, k))(jax.random.split(KEY, 2000))
    assert 0.0015 < float(jnp.std(noisy[:, 0])) < 0.0025  # the execution noise's std
    np.testing.assert_array_equal(reacher.step(CONFIG, centre, 0, KEY), centre)  # None has no noise


def test_the_expert_reaches_every_block_in_about_21_steps():
    demos = jax.vmap(lambda k: reacher.demonstration(CONFIG, k))(jax.random.split(KEY, 200))
    final = demos.positions[jnp.arange(200), demos.length]
    assert bool(jax.vmap(lambda p, b: reacher.success(CONFIG, p, b))(final, demos.block).all())
    assert 18 < float(demos.length.mean()) < 25  # the paper: 2,150 pairs from 100 demonstrations
    after = jnp.arange(CONFIG.max_demo_steps)[None] >= demos.length[:, None]
    assert bool((demos.actions[after] == 0).all()) and bool((demos.actions[~after] > 0).all())
    again = reacher.demonstration(CONFIG, jax.random.split(KEY, 200)[7])
    np.testing.assert_array_equal(again.actions, demos.actions[7])  # a pure function of the key


def test_episode_blocks_need_exactly_the_horizon_in_moves():
    for horizon in (3, 4):
        episodes = jax.vmap(lambda k, h=horizon: reacher.episode(CONFIG, k, h))(jax.random.split(KEY, 500))
        distance = np.abs(np.asarray(episodes.block - episodes.start)).sum(1)
        np.testing.assert_allclose(distance, horizon * 0.025, atol=1e-6)  # no move wasted or undone
        assert np.linalg.norm(np.asarray(episodes.block - episodes.start), axis=1).min() >= 0.05  # None never succeeds
        ends = jax.vmap(lambda s, m: reacher.path(CONFIG, s, m)[-1])(episodes.start, episodes.moves)
        np.testing.assert_allclose(ends, episodes.block, atol=1e-6)  # the reference moves lead to the block
        assert np.all(np.asarray(episodes.block) >= np.array(CONFIG.low) - 1e-6)


@pytest.mark.parametrize("seed", range(3))
def test_inverse_kinematics_keeps_the_ur5_link_lengths_over_the_whole_box(seed):
    corners = jnp.array(np.stack(np.meshgrid(*zip(CONFIG.low, CONFIG.high, strict=True))).reshape(3, -1).T)
    tips = jnp.concatenate([corners, jax.vmap(lambda k: reacher.sample_position(CONFIG, k))(
        jax.random.split(jax.random.key(seed), 100))])  # fmt: skip
    points = jax.vmap(reacher.arm_points)(tips)
    lengths = np.linalg.norm(np.diff(np.asarray(points), axis=1), axis=-1)
    np.testing.assert_allclose(lengths[:, 1:], np.broadcast_to([reacher.A2, reacher.A3, reacher.TOOL], (len(tips), 3)),
                               rtol=1e-4)  # fmt: skip
    np.testing.assert_allclose(points[:, -1], tips)
    assert np.all(points[:, 2, 2] > points[:, 1, 2])  # elbow up
