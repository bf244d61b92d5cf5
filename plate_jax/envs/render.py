"""A pure-JAX ray caster for the reaching scene (jit, vmap): the arm, its fingertip, the block, distractor cubes and a
checkered floor with shadows, seen by a pinhole camera from the side and above, so all three axes show.

One ray per pixel finds the nearest surface (capsules for the arm links, a sphere for the fingertip, axis-aligned
boxes for the block, the pedestal and the distractors, a plane for the floor); a shadow ray toward the light darkens
what is occluded. Appearance (camera jitter, light, colours, distractors, pixel noise) is drawn per episode; the
held-out set draws from disjoint ranges, the appearance gap of the evaluation.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from plate_jax.envs import reacher

FLOOR_Z = 0.3  # m, below the box (z >= 0.5): shadows on it show height
FOV = 0.8  # radians, vertical field of view
EYE, TARGET = (0.95, -0.85, 1.2), (0.0, 0.05, 0.68)
FLOOR_HALF = 0.8  # m: the floor is a square table around the arm; beyond it, the sky
LINK_RADII = (0.045, 0.04, 0.035, 0.02)  # base column, upper arm, forearm, tool
TIP_RADIUS, BLOCK_HALF = 0.022, 0.02
FAR = 1e3


class Appearance(NamedTuple):
    eye: jax.Array  # [3] camera position
    target: jax.Array  # [3] the point the camera looks at
    light: jax.Array  # [3] unit vector toward the light
    ambient: jax.Array  # [] share of light that reaches shadowed surfaces
    arm: jax.Array  # [3] RGB in [0, 1]
    tip: jax.Array  # [3]
    block: jax.Array  # [3]
    floor: jax.Array  # [2, 3] the checker's two colours
    sky: jax.Array  # [3]
    distractor_min: jax.Array  # [M, 3] corners of cubes on the floor
    distractor_max: jax.Array  # [M, 3]
    distractor_colour: jax.Array  # [M, 3]
    noise: jax.Array  # [] std of the pixel noise, in 0-255 units


def sample_appearance(key: jax.Array, *, held_out: bool = False, num_distractors: int = 3) -> Appearance:
    """Training appearances light from the camera's left and use one half of the hue circle; held-out ones the other."""
    keys = iter(jax.random.split(key, 16))
    u = lambda *shape: jax.random.uniform(next(keys), shape)  # noqa: E731
    side = 1.0 if held_out else 0.0
    azimuth = jnp.pi * (side + u())
    elevation = 0.6 + 0.5 * u()
    light = jnp.array(
        [jnp.cos(azimuth) * jnp.cos(elevation), jnp.sin(azimuth) * jnp.cos(elevation), jnp.sin(elevation)]
    )

    def colour(saturation, value, shape=()):
        hue = 0.5 * (side + u(*shape))
        return _hsv_to_rgb(hue, saturation * jnp.ones(shape), value * jnp.ones(shape))

    centre = jax.random.uniform(next(keys), (num_distractors, 2), minval=-0.45, maxval=0.55)
    half = 0.03 + 0.04 * u(num_distractors)
    centre = jnp.concatenate([centre, (FLOOR_Z + half)[:, None]], 1)
    return Appearance(
        eye=jnp.array(EYE) + 0.05 * jax.random.normal(next(keys), (3,)),
        target=jnp.array(TARGET) + 0.02 * jax.random.normal(next(keys), (3,)),
        light=light,
        ambient=0.25 + 0.2 * u(),
        arm=jnp.full(3, 0.55) + 0.25 * u(3),
        tip=jnp.array([1.0, 0.85, 0.1]) * (0.8 + 0.2 * u()),
        block=colour(0.9, 0.9),
        floor=jnp.stack([colour(0.4, 0.55), colour(0.4, 0.35)]),
        sky=colour(0.2, 0.9),
        distractor_min=centre - half[:, None],
        distractor_max=centre + half[:, None],
        distractor_colour=colour(0.8, 0.8, (num_distractors,)),
        noise=2.0 + 4.0 * u(),
    )


def _hsv_to_rgb(h, s, v):
    k = (jnp.array([5.0, 3.0, 1.0]) + h[..., None] * 6.0) % 6.0
    return v[..., None] - v[..., None] * s[..., None] * jnp.clip(jnp.minimum(k, 4.0 - k), 0.0, 1.0)


def _camera_axes(appearance: Appearance) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Unit forward, right and up vectors of the camera (z is up in the world)."""
    forward = appearance.target - appearance.eye
    forward /= jnp.linalg.norm(forward)
    right = jnp.cross(forward, jnp.array([0.0, 0.0, 1.0]))
    right /= jnp.linalg.norm(right)
    return forward, right, jnp.cross(right, forward)


def camera_rays(appearance: Appearance, size: int) -> jax.Array:
    """Unit ray directions [size, size, 3] through the pixel centres, row 0 at the top."""
    forward, right, up = _camera_axes(appearance)
    scale = jnp.tan(FOV / 2)
    coords = (jnp.arange(size) + 0.5) / size * 2 - 1  # -1..1
    x, y = jnp.meshgrid(coords * scale, -coords * scale)
    rays = forward + x[..., None] * right + y[..., None] * up
    return rays / jnp.linalg.norm(rays, axis=-1, keepdims=True)


def project(appearance: Appearance, point_3: jax.Array, size: int) -> jax.Array:
    """The pixel (row, column) where a world point appears: the inverse of camera_rays."""
    forward, right, up = _camera_axes(appearance)
    d = point_3 - appearance.eye
    scale = jnp.tan(FOV / 2)
    x, y = (d @ right) / (d @ forward) / scale, (d @ up) / (d @ forward) / scale
    return jnp.stack([(-y + 1) / 2 * size - 0.5, (x + 1) / 2 * size - 0.5])


class _Scene(NamedTuple):
    capsule_a: jax.Array  # [C, 3]
    capsule_b: jax.Array  # [C, 3]
    capsule_r: jax.Array  # [C]
    sphere_c: jax.Array  # [S, 3]
    sphere_r: jax.Array  # [S]
    box_min: jax.Array  # [X, 3]
    box_max: jax.Array  # [X, 3]
    colours: jax.Array  # [C + S + X + 2, 3]: capsules, spheres, boxes, then the two floor colours


def _scene(tip_3: jax.Array, block_3: jax.Array, appearance: Appearance) -> _Scene:
    points = reacher.arm_points(tip_3)
    pedestal_min = jnp.array([reacher.BASE[0] - 0.07, reacher.BASE[1] - 0.07, FLOOR_Z])
    pedestal_max = jnp.array([reacher.BASE[0] + 0.07, reacher.BASE[1] + 0.07, reacher.BASE[2]])
    boxes_min = jnp.concatenate([(block_3 - BLOCK_HALF)[None], pedestal_min[None], appearance.distractor_min])
    boxes_max = jnp.concatenate([(block_3 + BLOCK_HALF)[None], pedestal_max[None], appearance.distractor_max])
    colours = jnp.concatenate([
        jnp.tile(appearance.arm, (4, 1)), appearance.tip[None], appearance.block[None], appearance.arm[None] * 0.6,
        appearance.distractor_colour, appearance.floor,
    ])  # fmt: skip
    return _Scene(points[:-1], points[1:], jnp.array(LINK_RADII), tip_3[None], jnp.array([TIP_RADIUS]),
                  boxes_min, boxes_max, colours)  # fmt: skip


def _capsules(o, d, a_Mx3, b_Mx3, r_M):
    """Ray-capsule distances [C] (FAR: no hit), for a unit ray o + t d."""
    ba, oa = b_Mx3 - a_Mx3, o - a_Mx3
    baba, bard, baoa = (ba * ba).sum(-1), ba @ d, (ba * oa).sum(-1)
    rdoa, oaoa = oa @ d, (oa * oa).sum(-1)
    qa, qb, qc = baba - bard**2, baba * rdoa - baoa * bard, baba * oaoa - baoa**2 - r_M**2 * baba
    h = qb**2 - qa * qc
    t_body = (-qb - jnp.sqrt(jnp.maximum(h, 0.0))) / jnp.where(qa == 0, 1e-12, qa)
    y = baoa + t_body * bard
    body = (h >= 0) & (y > 0) & (y < baba) & (t_body > 0)
    oc = jnp.where((y <= 0)[:, None], oa, o - b_Mx3)  # the nearer cap
    cb, cc = oc @ d, (oc * oc).sum(-1) - r_M**2
    ch = cb**2 - cc
    t_cap = -cb - jnp.sqrt(jnp.maximum(ch, 0.0))
    cap = (h >= 0) & (ch > 0) & (t_cap > 0)
    return jnp.where(body, t_body, jnp.where(cap, t_cap, FAR))


def _spheres(o, d, c_Mx3, r_M):
    oc = o - c_Mx3
    b, c = oc @ d, (oc * oc).sum(-1) - r_M**2
    h = b**2 - c
    t = -b - jnp.sqrt(jnp.maximum(h, 0.0))
    return jnp.where((h > 0) & (t > 0), t, FAR)


def _boxes(o, d, low_Mx3, high_Mx3):
    """Ray-box distances [X] and the axis [X] of the face hit."""
    inv = 1.0 / jnp.where(jnp.abs(d) < 1e-9, 1e-9, d)
    t1, t2 = (low_Mx3 - o) * inv, (high_Mx3 - o) * inv
    near_Mx3 = jnp.minimum(t1, t2)
    t_near, t_far = near_Mx3.max(-1), jnp.maximum(t1, t2).min(-1)
    return jnp.where((t_near < t_far) & (t_near > 0), t_near, FAR), near_Mx3.argmax(-1)


def _floor(o, d):
    t = (FLOOR_Z - o[2]) / jnp.where(d[2] < -1e-9, d[2], -1e-9)
    x, y = o[0] + t * d[0], o[1] + t * d[1]
    return jnp.where((d[2] < -1e-9) & (jnp.abs(x) < FLOOR_HALF) & (jnp.abs(y - reacher.BASE[1]) < FLOOR_HALF), t, FAR)


def _nearest(scene: _Scene, o, d):
    """Distance, primitive index (the floor last) and box face axis of the first surface on the ray."""
    t_box, axis = _boxes(o, d, scene.box_min, scene.box_max)
    t_all = jnp.concatenate([_capsules(o, d, scene.capsule_a, scene.capsule_b, scene.capsule_r),
                             _spheres(o, d, scene.sphere_c, scene.sphere_r), t_box, _floor(o, d)[None]])  # fmt: skip
    index = t_all.argmin()
    return t_all[index], index, axis


def _shade(scene: _Scene, appearance: Appearance, o, d):
    t, index, axis = _nearest(scene, o, d)
    point = o + t * d
    num_capsules, num_spheres = len(scene.capsule_r), len(scene.sphere_r)
    num_boxes = len(scene.box_min)
    is_floor = index == num_capsules + num_spheres + num_boxes

    capsule = jnp.minimum(index, num_capsules - 1)
    ba = scene.capsule_b[capsule] - scene.capsule_a[capsule]
    along = jnp.clip((point - scene.capsule_a[capsule]) @ ba / (ba @ ba), 0.0, 1.0)
    n_capsule = point - scene.capsule_a[capsule] - along * ba
    n_sphere = point - scene.sphere_c[jnp.clip(index - num_capsules, 0, num_spheres - 1)]
    box = jnp.clip(index - num_capsules - num_spheres, 0, num_boxes - 1)
    n_box = -jnp.sign(d) * (jnp.arange(3) == axis[box])
    normal = jnp.select(
        [index < num_capsules, index < num_capsules + num_spheres, ~is_floor],
        [n_capsule, n_sphere, n_box],
        jnp.array([0.0, 0.0, 1.0]),
    )
    normal /= jnp.linalg.norm(normal) + 1e-12

    checker = (jnp.floor(point[0] / 0.1) + jnp.floor(point[1] / 0.1)) % 2
    colour = jnp.where(is_floor, scene.colours[-2 + checker.astype(jnp.int32)], scene.colours[index])
    shadow_t, _, _ = _nearest(scene, point + 1e-3 * normal, appearance.light)
    lit = (shadow_t >= FAR) & (normal @ appearance.light > 0)
    brightness = appearance.ambient + (1 - appearance.ambient) * lit * jnp.maximum(normal @ appearance.light, 0.0)
    return jnp.where(t >= FAR, appearance.sky, colour * brightness)


def render(tip_3: jax.Array, block_3: jax.Array, appearance: Appearance, key: jax.Array, size: int = 128) -> jax.Array:
    """The scene with the fingertip at tip_3 and the block at block_3: uint8 [size, size, 3]."""
    scene = _scene(tip_3, block_3, appearance)
    rays = camera_rays(appearance, size).reshape(-1, 3)
    rgb = jax.vmap(lambda d: _shade(scene, appearance, appearance.eye, d))(rays).reshape(size, size, 3)
    noisy = rgb * 255 + appearance.noise * jax.random.normal(key, rgb.shape)
    return jnp.clip(jnp.round(noisy), 0, 255).astype(jnp.uint8)


def render_many(tips_Bx3, blocks_Bx3, appearances: Appearance, keys_B, size: int = 128) -> jax.Array:
    """`render` over a batch of scenes: uint8 [B, size, size, 3]."""
    return jax.vmap(lambda tip, block, a, key: render(tip, block, a, key, size))(
        tips_Bx3, blocks_Bx3, appearances, keys_B
    )
