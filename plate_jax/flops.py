"""Model FLOPs, counted analytically from the architecture: the matrix products only (2 FLOPs per multiply-add).

Elementwise work (LayerNorm, softmax, GELU, Adam) is left out, as in the usual model-FLOPs utilisation; the
benchmarks divide these counts by measured time and by a measured matmul roofline.

A PlanningTransformer sample has N = T + 1 observations of dimension O (feature vectors) and T tokens; F is the
encoder's hidden width, S the state size, D the model width, Fm a block's MLP width, V the actions (the package's
shape legend); I = O, or K with whitening onto K principal directions; G = 1 with the goal state in every token
(goal_input), else 0:
    whitening   2 O K (N + 1)                      ((o_t - mean) @ basis for each observation and the goal; fixed)
    encoder     2 I F (N + 1)  +  2 F S N         (W_o o_t for each observation, W_g o_g once; Dense(F -> S))
    tokens      2 T ((1 + G) S + V) D              (token projection of concat(state, [goal state,] one-hot action))
    per layer   2 T (3 D D + D D + 2 D Fm)  +  4 T L D    (qkv, out, MLP; scores and weighted values over L keys)
    heads       2 T D (S + V)                      (state head, action head)
with the state head seeing a_t (state_sees_action: Dense(D -> D) of the output plus a_t's embedding, GELU, then
Dense(D -> S)) the heads are 2 T D (D + S + V);
with L = T (the teacher-forced pass scores all T keys; the causal mask does not skip any); trained on predicted
states (state_inputs = predicted), the transformer runs T times. Training adds the backward pass, twice the forward
(input and weight gradients), except for the encoder's first layer, whose input is data (no input gradient; its
layer norm's scale and offset are folded into its kernels: model.StateEncoder), and the whitening, which is fixed
(forward only). Planning runs one encoder call on (o_1, o_g) and (o_g, o_g), then per beam and step one token through
the stack with L = T cached keys (and a state seeing a_t through its last layer once for each of the V actions).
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
    whitening: int = 0  # the fixed projection onto the principal directions, before the first layer

    @property
    def forward(self) -> int:
        return self.whitening + self.encoder_input + self.encoder_rest + self.transformer

    @property
    def train(self) -> int:
        """Forward and backward: the backward pass costs twice the forward, less the input gradient of the data
        and the fixed whitening's both gradients."""
        return 3 * self.forward - self.encoder_input - 2 * self.whitening


def _check(model: PlanningTransformer) -> None:
    if model.encoder.kind != "mlp":
        raise ValueError(f"FLOPs are counted for the feature encoder (kind 'mlp'), not {model.encoder.kind!r}")


def _token_flops(model: PlanningTransformer, num_keys: int, num_next_states: int = 1) -> int:
    """One token through the token projection, every block (attending over `num_keys` keys), the action head and
    the state head, for `num_next_states` actions a_t when the state head sees them."""
    d, m, s, v = model.d_model, model.mlp_dim, model.state_dim, model.num_actions
    per_layer = 2 * (3 * d * d + d * d + 2 * d * m) + 4 * num_keys * d
    state_head = 2 * d * d * model.state_sees_action + 2 * d * s * num_next_states
    return 2 * ((1 + model.goal_input) * s + v) * d + model.num_layers * per_layer + 2 * d * v + state_head


def _encoder_flops(model: PlanningTransformer, obs_dim: int, num_obs: int) -> tuple[int, int, int]:
    """The whitening, first layer and rest of the encoder on `num_obs` observations and their one goal."""
    k = min(model.encoder.whiten, obs_dim)
    f, s = model.encoder.hidden, model.state_dim
    return 2 * obs_dim * k * (num_obs + 1), 2 * (k or obs_dim) * f * (num_obs + 1), 2 * f * s * num_obs


def sample_flops(model: PlanningTransformer, obs_dim: int, horizon: int) -> Flops:
    """FLOPs of one training sample (T = horizon actions, T + 1 observations of `obs_dim` features)."""
    _check(model)
    whitening, encoder_input, encoder_rest = _encoder_flops(model, obs_dim, num_obs=horizon + 1)
    passes = horizon if model.state_inputs == "predicted" else 1
    return Flops(
        encoder_input=encoder_input,
        encoder_rest=encoder_rest,
        transformer=passes * horizon * _token_flops(model, num_keys=horizon),
        whitening=whitening,
    )


def plan_flops(model: PlanningTransformer, obs_dim: int, horizon: int, beam_size: int) -> int:
    """FLOPs of planning one trajectory: s_1 = f(o_1, o_g) and s_g = f(o_g, o_g), then `horizon` steps of one token
    per beam."""
    _check(model)
    encoder = sum(_encoder_flops(model, obs_dim, num_obs=2))
    next_states = model.num_actions if model.state_sees_action else 1  # the state after each action, or one for all
    return encoder + horizon * beam_size * _token_flops(model, num_keys=horizon, num_next_states=next_states)
