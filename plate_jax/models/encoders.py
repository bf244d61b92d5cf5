"""The encoder f(o_t, o_g) -> s_t that every planner shares: feature vectors (StateEncoder) or images
(ImageStateEncoder), chosen and sized by one EncoderConfig (config.model.encoder)."""

from __future__ import annotations

import dataclasses

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np


@dataclasses.dataclass(frozen=True)
class EncoderConfig:
    """config.model.encoder: which encoder, its hidden width F and the latent state size S (L_s)."""

    kind: str = "mlp"  # mlp for feature vectors, conv for uint8 images
    hidden: int = 64
    state_dim: int = 32
    whiten: int = 0  # mlp: each observation projected on the top `whiten` principal directions of the training
    #                  observations (at most its width), whitened (fit_whitening), in place of the layer norm; 0: off
    keypoints: int = 0  # conv: the last feature map read out as this many spatial-softmax keypoints; 0: flattened
    chromaticity: bool = False  # conv: each pixel divided by its brightness (chromaticity), shading taken out


class StateEncoder(nn.Module):
    """f(o_t, o_g) for feature vectors: standardise each, Dense(hidden) on concat(o_t, o_g), LeakyReLU, then
    Dense(state_dim).

    Standardising is a layer norm, or with `whiten` = K a fixed projection on the training observations' top K
    principal directions, each scaled to unit variance (WHITENING, set by fit_whitening and never trained). Either way
    one learned per-input scale and offset follows, shared by o_t and o_g. The layer norm puts features of any scale
    (3200-d CrossTask vectors, generated worlds) in the same regime; whitening also takes out the few directions of
    large variance that gradient descent would otherwise spend itself on (per-video looks, in real and generated
    features alike). The paper does not say how it scaled its inputs.
    Computed as the same function, faster: the first layer is W_o o_t + W_g o_g, so the goal's term is computed once
    per sequence rather than once per observation, and the scale and offset are folded into W_o and W_g, so their
    gradients need no backward pass over the [rows, O] inputs. Each half of the kernel is initialised as its half of
    one Dense over the 2 O concatenated inputs.
    """

    hidden: int = 64
    state_dim: int = 32
    whiten: int = 0

    @nn.compact
    def __call__(self, obs_BxNxO: jax.Array, goal_BxO: jax.Array) -> jax.Array:
        """States [B, N, S] of the N observations of each sequence, all with that sequence's goal."""
        k = min(self.whiten, obs_BxNxO.shape[-1])  # at most the observation's width
        if k:
            mean_O = self.param(WHITENING[0], nn.initializers.zeros, (obs_BxNxO.shape[-1],))
            basis_OxK = self.param(WHITENING[1], nn.initializers.zeros, (obs_BxNxO.shape[-1], k))
            mean_O, basis_OxK = jax.lax.stop_gradient(mean_O), jax.lax.stop_gradient(basis_OxK)
            standardise = lambda x: (x.astype(jnp.float32) - mean_O) @ basis_OxK  # noqa: E731
        else:
            standardise = lambda x: nn.LayerNorm(use_scale=False, use_bias=False)(x.astype(jnp.float32))  # noqa: E731
        o, f = k or obs_BxNxO.shape[-1], self.hidden
        half = nn.initializers.variance_scaling(0.5, "fan_in", "truncated_normal")  # lecun_normal over 2 O inputs
        scale_O = self.param("input_scale", nn.initializers.ones, (o,))
        offset_O = self.param("input_offset", nn.initializers.zeros, (o,))
        obs_OxF, goal_OxF = self.param("obs_kernel", half, (o, f)), self.param("goal_kernel", half, (o, f))
        bias_F = self.param("bias", nn.initializers.zeros, (f,)) + offset_O @ (obs_OxF + goal_OxF)
        h_BxNxF = standardise(obs_BxNxO) @ (scale_O[:, None] * obs_OxF)
        goal_BxF = standardise(goal_BxO) @ (scale_O[:, None] * goal_OxF)
        return unit_scale(nn.Dense(self.state_dim)(nn.leaky_relu(h_BxNxF + goal_BxF[:, None] + bias_F)))


WHITENING = ("whitening_mean", "whitening_basis")  # StateEncoder's fixed parameters: fit, never trained or decayed


def fit_whitening(obs_RxO: np.ndarray, k: int) -> dict[str, np.ndarray]:
    """The mean [O] and the whitening basis [O, K] of R observations: x -> (x - mean) @ basis has the top K principal
    components of the observations, each with unit variance over them."""
    if not 0 < k <= min(obs_RxO.shape):
        raise ValueError(f"config.model.encoder.whiten={k} must lie in 1..{min(obs_RxO.shape)} (observations, width)")
    mean_O = obs_RxO.mean(0, dtype=np.float64)
    centred_RxO = (obs_RxO - mean_O).astype(np.float32)
    covariance_OxO = (centred_RxO.T @ centred_RxO).astype(np.float64) / len(obs_RxO)
    variance_O, directions_OxO = np.linalg.eigh(covariance_OxO)  # ascending
    top = np.arange(len(variance_O) - 1, len(variance_O) - 1 - k, -1)
    basis_OxK = directions_OxO[:, top] / np.sqrt(np.maximum(variance_O[top], 1e-12))
    basis_OxK *= np.where(basis_OxK[np.abs(basis_OxK).argmax(0), np.arange(k)] < 0, -1.0, 1.0)  # a fixed sign
    return {WHITENING[0]: mean_O.astype(np.float32), WHITENING[1]: basis_OxK.astype(np.float32)}


class ImageStateEncoder(nn.Module):
    """f(o_t, o_g) for uint8 images: a small conv net over the channel-stacked pair and its difference (the
    difference shows what must change between the two), then the same two Dense layers.

    With `keypoints` = K the last feature map reaches the Dense layers as K keypoints (spatial_softmax of a 1x1
    conv to K channels): where in the frame each channel fires, 2 K coordinates in place of every cell's value, the
    read-out of deep visuomotor policies (Levine et al., JMLR 2016) for tasks that turn on positions, as reaching does.
    With `chromaticity` the net sees each pixel's colour divided by its brightness (chromaticity), in place of the
    colour itself.
    """

    hidden: int = 64
    state_dim: int = 32
    keypoints: int = 0
    chromaticity: bool = False
    channels: tuple[int, ...] = (16, 32, 32, 32)

    @nn.compact
    def __call__(self, obs_BxNxYxXx3: jax.Array, goal_BxYxXx3: jax.Array) -> jax.Array:
        """States [B, N, S] of the N images of each sequence, all with that sequence's goal image."""
        b, n = obs_BxNxYxXx3.shape[:2]
        obs = obs_BxNxYxXx3.reshape(b * n, *obs_BxNxYxXx3.shape[2:]).astype(jnp.float32) / 255.0
        goal = jnp.repeat(goal_BxYxXx3, n, axis=0).astype(jnp.float32) / 255.0
        centre = 0.5
        if self.chromaticity:
            obs, goal, centre = chromaticity(obs), chromaticity(goal), 1.0
        x = jnp.concatenate([obs - centre, goal - centre, obs - goal], -1)
        for channels in self.channels:
            x = nn.relu(nn.Conv(channels, (3, 3), strides=(2, 2))(x))
        if self.keypoints:
            x = spatial_softmax(nn.Conv(self.keypoints, (1, 1))(x))
        x = nn.leaky_relu(nn.Dense(self.hidden)(x.reshape(b, n, -1)))
        return unit_scale(nn.Dense(self.state_dim)(x))


def chromaticity(rgb_Bx___x3: jax.Array) -> jax.Array:
    """Each pixel's colour divided by its brightness, the mean of its channels (in [0, 1], plus one grey level so
    that black stays finite): a grey pixel becomes (1, 1, 1) whatever its level. A surface that is lit, shaded or in
    shadow reflects its colour times one factor, so its chromaticity does not depend on the light."""
    return rgb_Bx___x3 / (rgb_Bx___x3.mean(-1, keepdims=True) + 1.0 / 255.0)


def spatial_softmax(logits_BxYxXxK: jax.Array) -> jax.Array:
    """Each channel's expected position [B, K, 2] (x then y, each in [-1, 1] from the first column or row to the
    last) under the softmax of its logits over the Y X cells."""
    b, y, x, k = logits_BxYxXxK.shape
    p_BxYXxK = jax.nn.softmax(logits_BxYxXxK.reshape(b, y * x, k), axis=1)
    ys_Y, xs_X = jnp.linspace(-1.0, 1.0, y), jnp.linspace(-1.0, 1.0, x)
    grid_YXx2 = jnp.stack(jnp.meshgrid(xs_X, ys_Y), -1).reshape(y * x, 2)  # (x, y) of each cell, row-major
    return jnp.einsum("bck,cd->bkd", p_BxYXxK, grid_YXx2)


def make_encoder(config: EncoderConfig) -> nn.Module:
    """The encoder f: encoder(obs_BxNx..., goal_Bx...) -> states [B, N, S]."""
    encoders = {"mlp": StateEncoder, "conv": ImageStateEncoder}
    if config.kind not in encoders:
        raise ValueError(f"config.model.encoder.kind must be one of {sorted(encoders)}, got {config.kind!r}")
    if config.kind == "conv":
        if config.whiten:
            raise ValueError("config.model.encoder.whiten applies to feature vectors (kind mlp), not to images")
        return ImageStateEncoder(config.hidden, config.state_dim, config.keypoints, config.chromaticity)
    for field in ("keypoints", "chromaticity"):
        if getattr(config, field):
            raise ValueError(f"config.model.encoder.{field} applies to images (kind conv), not to feature vectors")
    return StateEncoder(config.hidden, config.state_dim, config.whiten)


def unit_scale(s_BxS: jax.Array) -> jax.Array:
    """States with zero mean and unit variance over their S entries: the state loss can neither shrink nor inflate
    them, so its value compares across runs and with a constant predictor's."""
    return nn.LayerNorm(use_bias=False, use_scale=False, name="state_norm")(s_BxS)
