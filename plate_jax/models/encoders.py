"""The encoder f(o_t, o_g) -> s_t that every planner shares: feature vectors (StateEncoder) or images
(ImageStateEncoder), chosen and sized by one EncoderConfig (config.model.encoder)."""

from __future__ import annotations

import dataclasses

import flax.linen as nn
import jax
import jax.numpy as jnp


@dataclasses.dataclass(frozen=True)
class EncoderConfig:
    """config.model.encoder: which encoder, its hidden width F and the latent state size S (L_s)."""

    kind: str = "mlp"  # mlp for feature vectors, conv for uint8 images
    hidden: int = 64
    state_dim: int = 32


class StateEncoder(nn.Module):
    """f(o_t, o_g) for feature vectors: LayerNorm each, Dense(hidden) on concat(o_t, o_g), LeakyReLU, Dense(state_dim).

    The layer norm (one learned per-feature scale and offset, shared by o_t and o_g) puts features of any scale
    (3200-d CrossTask vectors, generated worlds) in the same regime; the paper does not say how it scaled its inputs.
    Computed as the same function, faster: the first layer is W_o o_t + W_g o_g, so the goal's term is computed once
    per sequence rather than once per observation, and the scale and offset are folded into W_o and W_g, so their
    gradients need no backward pass over the [rows, O] inputs. Each half of the kernel is initialised as its half of
    one Dense over the 2 O concatenated inputs.
    """

    hidden: int = 64
    state_dim: int = 32

    @nn.compact
    def __call__(self, obs_BxNxO: jax.Array, goal_BxO: jax.Array) -> jax.Array:
        """States [B, N, S] of the N observations of each sequence, all with that sequence's goal."""
        o, f = obs_BxNxO.shape[-1], self.hidden
        half = nn.initializers.variance_scaling(0.5, "fan_in", "truncated_normal")  # lecun_normal over 2 O inputs
        scale_O = self.param("input_scale", nn.initializers.ones, (o,))
        offset_O = self.param("input_offset", nn.initializers.zeros, (o,))
        obs_OxF, goal_OxF = self.param("obs_kernel", half, (o, f)), self.param("goal_kernel", half, (o, f))
        bias_F = self.param("bias", nn.initializers.zeros, (f,)) + offset_O @ (obs_OxF + goal_OxF)
        standardise = lambda x: nn.LayerNorm(use_scale=False, use_bias=False)(x.astype(jnp.float32))  # noqa: E731
        h_BxNxF = standardise(obs_BxNxO) @ (scale_O[:, None] * obs_OxF)
        goal_BxF = standardise(goal_BxO) @ (scale_O[:, None] * goal_OxF)
        return unit_scale(nn.Dense(self.state_dim)(nn.leaky_relu(h_BxNxF + goal_BxF[:, None] + bias_F)))


class ImageStateEncoder(nn.Module):
    """f(o_t, o_g) for uint8 images: a small conv net over the channel-stacked pair and its difference (the
    difference shows what must change between the two), then the same two Dense layers."""

    hidden: int = 64
    state_dim: int = 32
    channels: tuple[int, ...] = (16, 32, 32, 32)

    @nn.compact
    def __call__(self, obs_BxNxYxXx3: jax.Array, goal_BxYxXx3: jax.Array) -> jax.Array:
        """States [B, N, S] of the N images of each sequence, all with that sequence's goal image."""
        b, n = obs_BxNxYxXx3.shape[:2]
        obs = obs_BxNxYxXx3.reshape(b * n, *obs_BxNxYxXx3.shape[2:]).astype(jnp.float32) / 255.0
        goal = jnp.repeat(goal_BxYxXx3, n, axis=0).astype(jnp.float32) / 255.0
        x = jnp.concatenate([obs - 0.5, goal - 0.5, obs - goal], -1)
        for channels in self.channels:
            x = nn.relu(nn.Conv(channels, (3, 3), strides=(2, 2))(x))
        x = nn.leaky_relu(nn.Dense(self.hidden)(x.reshape(b, n, -1)))
        return unit_scale(nn.Dense(self.state_dim)(x))


def make_encoder(config: EncoderConfig) -> nn.Module:
    """The encoder f: encoder(obs_BxNx..., goal_Bx...) -> states [B, N, S]."""
    encoders = {"mlp": StateEncoder, "conv": ImageStateEncoder}
    if config.kind not in encoders:
        raise ValueError(f"config.model.encoder.kind must be one of {sorted(encoders)}, got {config.kind!r}")
    return encoders[config.kind](config.hidden, config.state_dim)


def unit_scale(s_BxS: jax.Array) -> jax.Array:
    """States with zero mean and unit variance over their S entries: the state loss can neither shrink nor inflate
    them, so its value compares across runs and with a constant predictor's."""
    return nn.LayerNorm(use_bias=False, use_scale=False, name="state_norm")(s_BxS)
