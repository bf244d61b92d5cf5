"""Model FLOPs, counted analytically from the architecture: the matrix products only (2 FLOPs per multiply-add).

Elementwise work (LayerNorm, softmax, GELU, Adam) is left out, as in the usual model-FLOPs utilisation; the
benchmarks divide these counts by measured time and by a measured matmul roofline.

A PlanningTransformer sample has N = T + 1 observations of dimension O (feature vectors) and T tokens; F is the
encoder's hidden width, D the model width, Fm a block's MLP width (the package's shape legend):
    encoder     2 O F (N + 1)  +  2 F S N         (W_o o_t for each observation, W_g o_g once; Dense(F -> S))
    tokens      2 T (S + V) D                      (token projection of concat(state, one-hot action))
    per layer   2 T (3 D D + D D + 2 D Fm)  +  4 T L D    (qkv, out, MLP; scores and weighted values over L keys)
    heads       2 T D (S + V)                      (state head, action head)
with L = T (the teacher-forced pass scores all T keys; the causal mask does not skip any). Training adds the backward
pass, twice the forward (input and weight gradients), except for the encoder's first layer, whose input is data (its
layer norm's scale and offset are folded into its kernels: model.StateEncoder).
Planning runs, per beam and step, one token through the stack with L = T cached keys, after one encoder call.
"""

from __future__ import annotations

import dataclasses

from plate_jax.models import PlanningTransformer


@dataclasses.dataclass(frozen=True)
class Flops:
    """FLOPs of one sample's teacher-forced pass, by part."""

    encoder_input: int  # the first encoder layer, W_o o_t and W_g o_g
    encoder_rest: int
    transformer: int  # token projection, blocks and heads

    @property
    def forward(self) -> int:
        return self.encoder_input + self.encoder_rest + self.transformer

    @property
    def train(self) -> int:
        """Forward and backward: the backward pass costs twice the forward, less the input gradient of the data."""
        return 3 * self.forward - self.encoder_input


def _check(model: PlanningTransformer) -> None:
    if model.encoder.kind != "mlp":
        raise ValueError(f"FLOPs are counted for the feature encoder (kind 'mlp'), not {model.encoder.kind!r}")


def _token_flops(model: PlanningTransformer, num_keys: int) -> int:
    """One token through the token projection, every block (attending over `num_keys` keys) and both heads."""
    d, m, s, v = model.d_model, model.mlp_dim, model.state_dim, model.num_actions
    per_layer = 2 * (3 * d * d + d * d + 2 * d * m) + 4 * num_keys * d
    return 2 * (s + v) * d + model.num_layers * per_layer + 2 * d * (s + v)


def sample_flops(model: PlanningTransformer, obs_dim: int, horizon: int) -> Flops:
    """FLOPs of one training sample (T = horizon actions, T + 1 observations of `obs_dim` features)."""
    _check(model)
    f, s, n = model.encoder.hidden, model.state_dim, horizon + 1
    return Flops(
        encoder_input=2 * obs_dim * f * (n + 1),
        encoder_rest=2 * f * s * n,
        transformer=horizon * _token_flops(model, num_keys=horizon),
    )


def plan_flops(model: PlanningTransformer, obs_dim: int, horizon: int, beam_size: int) -> int:
    """FLOPs of planning one trajectory: s_1 = f(o_1, o_g), then `horizon` steps of one token per beam."""
    _check(model)
    f, s = model.encoder.hidden, model.state_dim
    encoder = 2 * obs_dim * f * 2 + 2 * f * s
    return encoder + horizon * beam_size * _token_flops(model, num_keys=horizon)
