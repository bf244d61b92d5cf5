"""Training-time augmentation: one random transform per image window (a shift, tone curves, a shadow, a colour
change), and noise and dropout on feature windows.

All frames of a window (the observations and the goal) get the same transform, so what changes between them, the
arm's motion, is kept while the appearance the network could memorise (where the scene sits in the frame, its colours)
varies from step to step: with 100 demonstrations there are only 100 appearances to memorise.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

GAIN = (0.6, 1.4)  # per-channel gain range
OFFSET = 40.0  # per-channel offset range, +-, in 0-255 units
TONE_KNOTS = 5  # a tone curve's knots, evenly spaced over [0, 255]
SHADE = (0.4, 1.0)  # range of the factor that darkens a window's shadowed half-plane


def augment_features(obs_BxNxO: jax.Array, key: jax.Array, *, noise: float, dropout: float) -> jax.Array:
    """Feature windows: Gaussian noise of `noise` times each observation's own standard deviation (so it is
    scale-free), then each feature dropped with probability `dropout` (the rest scaled by 1 / (1 - dropout))."""
    noise_key, dropout_key = jax.random.split(key)
    x = obs_BxNxO.astype(jnp.float32)
    if noise:
        x = x + noise * x.std(-1, keepdims=True) * jax.random.normal(noise_key, x.shape)
    if dropout:
        x = jnp.where(jax.random.bernoulli(dropout_key, 1 - dropout, x.shape), x / (1 - dropout), 0.0)
    return x


def augment_windows(
    obs_BxNxYxXxC: jax.Array, key: jax.Array, *, shift: int, colour: bool, tone: bool = False, shadow: bool = False
) -> jax.Array:
    """float32 windows: each translated by up to `shift` pixels (edge padded); with `tone`, each channel mapped by a
    random tone curve (tone_curves); with `shadow`, one side of a random line darkened (half_plane_shadows); with
    `colour`, its channels permuted, scaled by a gain in GAIN and offset by up to OFFSET, clipped to [0, 255]."""
    b, n, h, w, c = obs_BxNxYxXxC.shape
    shift_key, perm_key, gain_key, offset_key = jax.random.split(key, 4)
    x = obs_BxNxYxXxC.astype(jnp.float32)
    if shift:
        padded = jnp.pad(x, ((0, 0), (0, 0), (shift, shift), (shift, shift), (0, 0)), mode="edge")
        corner_Bx2 = jax.random.randint(shift_key, (b, 2), 0, 2 * shift + 1)
        crop = lambda window, yx: jax.lax.dynamic_slice(window, (0, yx[0], yx[1], 0), (n, h, w, c))  # noqa: E731
        x = jax.vmap(crop)(padded, corner_Bx2)
    if tone:
        x = tone_curves(x, jax.random.fold_in(key, 5))  # folded in: the other transforms keep their keys
    if shadow:
        x = half_plane_shadows(x, jax.random.fold_in(key, 6))
    if colour:
        perm_BxC = jax.vmap(lambda k: jax.random.permutation(k, c))(jax.random.split(perm_key, b))
        x = jnp.take_along_axis(x, perm_BxC[:, None, None, None, :], axis=-1)
        gain = jax.random.uniform(gain_key, (b, 1, 1, 1, c), minval=GAIN[0], maxval=GAIN[1])
        offset = jax.random.uniform(offset_key, (b, 1, 1, 1, c), minval=-OFFSET, maxval=OFFSET)
        x = jnp.clip(x * gain + offset, 0.0, 255.0)
    return x


def tone_curves(x_BxNxYxXxC: jax.Array, key: jax.Array) -> jax.Array:
    """Each window's channel c mapped by v -> (1 - m) v + m g_c(v), g_c piecewise linear through TONE_KNOTS knots
    whose values are uniform in [0, 255] (so g_c need not be monotone) and m uniform in [0, 1]. What is dark can
    turn light, as an object does when the light moves to its other side; shapes and edges stay."""
    b, c = x_BxNxYxXxC.shape[0], x_BxNxYxXxC.shape[-1]
    knot_key, mix_key = jax.random.split(key)
    values_BxCxK = jax.random.uniform(knot_key, (b, c, TONE_KNOTS), maxval=255.0)
    mix_B = jax.random.uniform(mix_key, (b,))
    grid_K = jnp.linspace(0.0, 255.0, TONE_KNOTS)
    per_channel = jax.vmap(lambda v, k: jnp.interp(v, grid_K, k), in_axes=(-1, 0), out_axes=-1)
    curved = jax.vmap(per_channel)(x_BxNxYxXxC, values_BxCxK)
    m = mix_B[:, None, None, None, None]
    return (1 - m) * x_BxNxYxXxC + m * curved


def half_plane_shadows(x_BxNxYxXxC: jax.Array, key: jax.Array) -> jax.Array:
    """Each window's pixels on one side of a random line scaled by one factor uniform in SHADE, in every frame: a
    shadow edge where the scene has none. The line's normal points anywhere; it passes at most half the way from the
    frame's centre to its edge, so both sides hold a good part of the frame. The light that casts real shadows and
    shades faces differs between appearances; a network that reads positions through them reads them wrongly under
    another light."""
    b, _, h, w, _ = x_BxNxYxXxC.shape
    angle_key, offset_key, factor_key = jax.random.split(key, 3)
    angle_B = jax.random.uniform(angle_key, (b,), maxval=2 * jnp.pi)
    offset_B = jax.random.uniform(offset_key, (b,), minval=-0.5, maxval=0.5)
    factor_B = jax.random.uniform(factor_key, (b,), minval=SHADE[0], maxval=SHADE[1])
    ys_YxX, xs_YxX = jnp.meshgrid(jnp.linspace(-1.0, 1.0, h), jnp.linspace(-1.0, 1.0, w), indexing="ij")
    along_BxYxX = jnp.cos(angle_B)[:, None, None] * xs_YxX + jnp.sin(angle_B)[:, None, None] * ys_YxX
    gain_BxYxX = jnp.where(along_BxYxX > offset_B[:, None, None], factor_B[:, None, None], 1.0)
    return x_BxNxYxXxC * gain_BxYxX[:, None, :, :, None]
