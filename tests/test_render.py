"""The renderer: projections of known points, depth order, shadows and held-out appearances, and that every action
visibly changes the image."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from plate_jax.envs import reacher, render

KEY = jax.random.key(0)
SIZE = 96
CLEAN = render.sample_appearance(jax.random.key(1))._replace(noise=jnp.array(0.0))
TIP = jnp.array([0.05, 0.1, 0.8])
BLOCK = jnp.array([-0.1, 0.3, 0.6])
image = jax.jit(render.render, static_argnames="size")


def test_projection_inverts_the_camera_rays_and_centres_the_target():
    np.testing.assert_allclose(render.project(CLEAN, CLEAN.target, SIZE), [SIZE / 2 - 0.5] * 2, atol=1e-3)
    rays = render.camera_rays(CLEAN, SIZE)
    for row, col in ((0, 0), (10, 70), (95, 3)):
        np.testing.assert_allclose(render.project(CLEAN, CLEAN.eye + 1.7 * rays[row, col], SIZE), [row, col], atol=1e-3)


def pixel(img, point):
    row, col = np.round(np.asarray(render.project(CLEAN, point, SIZE))).astype(int)
    assert 0 <= row < SIZE and 0 <= col < SIZE, (point, row, col)
    return img[row, col].astype(int)


def test_the_fingertip_appears_where_it_projects():
    red = image(TIP, BLOCK, CLEAN._replace(tip=jnp.array([1.0, 0.0, 0.0])), KEY, size=SIZE)
    blue = image(TIP, BLOCK, CLEAN._replace(tip=jnp.array([0.0, 0.0, 1.0])), KEY, size=SIZE)
    at_tip_red, at_tip_blue = pixel(red, TIP), pixel(blue, TIP)
    assert at_tip_red[0] > at_tip_red[2] and at_tip_blue[2] > at_tip_blue[0]
    changed = np.abs(red.astype(int) - blue.astype(int)).sum(-1) > 0
    assert 0 < changed.sum() < 40  # only the small sphere changes


def test_nearer_surfaces_hide_farther_ones():
    between = CLEAN.eye + 0.6 * (TIP - CLEAN.eye)  # the block on the line of sight, in front of the fingertip
    base = image(TIP, between, CLEAN, KEY, size=SIZE)
    other_tip = image(TIP, between, CLEAN._replace(tip=jnp.array([0.0, 0.0, 1.0])), KEY, size=SIZE)
    other_block = image(TIP, between, CLEAN._replace(block=jnp.array([0.0, 0.0, 1.0])), KEY, size=SIZE)
    np.testing.assert_array_equal(pixel(base, TIP), pixel(other_tip, TIP))  # the tip is hidden
    assert np.abs(pixel(base, TIP) - pixel(other_block, TIP)).sum() > 30  # the block shows


def test_objects_cast_shadows_on_the_floor():
    shadow = jnp.array([0.25, 0.3, render.FLOOR_Z])  # open floor, in view
    block = shadow + 0.3 / CLEAN.light[2] * CLEAN.light  # 0.3 m above it, toward the light
    here = image(TIP, block, CLEAN, KEY, size=SIZE)
    elsewhere = image(TIP, jnp.array([-0.3, 0.5, 0.95]), CLEAN, KEY, size=SIZE)
    assert pixel(here, shadow).sum() < 0.8 * pixel(elsewhere, shadow).sum()


def test_every_action_visibly_changes_the_image():
    config = dataclasses.replace(reacher.ReacherConfig(), noise=0.0)
    start = jnp.array([0.0, 0.05, 0.75])
    before = image(start, BLOCK, CLEAN, KEY, size=128).astype(int)
    for action in range(1, 7):
        after = image(reacher.step(config, start, action, KEY), BLOCK, CLEAN, KEY, size=128).astype(int)
        assert (np.abs(after - before).sum(-1) > 30).sum() >= 10, reacher.ACTIONS[action]


def test_held_out_appearances_come_from_disjoint_ranges_and_batches_render_alike():
    keys = jax.random.split(KEY, 50)
    train = jax.vmap(lambda k: render.sample_appearance(k))(keys)
    held_out = jax.vmap(lambda k: render.sample_appearance(k, held_out=True))(keys)
    azimuth = lambda a: np.arctan2(np.asarray(a.light[:, 1]), np.asarray(a.light[:, 0])) % (2 * np.pi)  # noqa: E731
    assert azimuth(train).max() < np.pi <= azimuth(held_out).min()
    tips = jnp.stack([TIP, BLOCK])
    batch = jax.vmap(lambda t, a, k: render.render(t, BLOCK, a, k, size=32))(
        tips, jax.tree.map(lambda x: x[:2], train), keys[:2]
    )
    one = render.render(tips[1], BLOCK, jax.tree.map(lambda x: x[1], train), keys[1], size=32)
    assert batch.dtype == jnp.uint8 and batch.shape == (2, 32, 32, 3)
    np.testing.assert_array_equal(batch[1], one)
