"""PlaTe's loss: sum_t ||s_hat_{t+1} - s_{t+1}||_2 + CE(logits_t, a_t), per sample, weighted by config fields.

The state target s_{t+1} = f(o_{t+1}, o_g) comes from the same encoder, and by default the gradient flows into it, as
the paper's loss is written; `state_target_gradient=False` puts stop_gradient on it instead. The encoder's states have
unit scale (models.encoders.unit_scale), so the state loss cannot be lowered by shrinking them; collapse to one point
would still lower it, which is why every logged step reports the state error beside a constant predictor's (the batch
mean).
"""

import jax
import jax.numpy as jnp
import optax


def plate_loss(
    states_BxNxS: jax.Array,
    next_BxTxS: jax.Array,
    logits_BxTxV: jax.Array,
    actions_BxT: jax.Array,
    *,
    state_weight: float = 1.0,
    action_weight: float = 1.0,
    state_target_gradient: bool = True,
    label_smoothing: float = 0.0,
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Mean loss over the batch, and per-sample terms [B] (state error, cross-entropy, correct actions). With
    label_smoothing, the action loss is the cross-entropy against targets smoothed by it (optax.smooth_labels); the
    reported cross_entropy stays the plain one."""
    target_BxTxS = states_BxNxS[:, 1:]
    if not state_target_gradient:
        target_BxTxS = jax.lax.stop_gradient(target_BxTxS)
    state_error_B = _l2(next_BxTxS - target_BxTxS).sum(1)
    ce_B = optax.softmax_cross_entropy_with_integer_labels(logits_BxTxV, actions_BxT).sum(1)
    action_loss_B = ce_B
    if label_smoothing:
        targets_BxTxV = optax.smooth_labels(jax.nn.one_hot(actions_BxT, logits_BxTxV.shape[-1]), label_smoothing)
        action_loss_B = optax.softmax_cross_entropy(logits_BxTxV, targets_BxTxV).sum(1)
    loss_B = state_weight * state_error_B + action_weight * action_loss_B
    # A constant predictor (the batch mean of the targets) is the bar a collapsed or useless state head would meet.
    constant_error_B = _l2(target_BxTxS - target_BxTxS.mean(0, keepdims=True)).sum(1)
    terms = {
        "loss": loss_B,
        "state_error": state_error_B,
        "state_error_constant": jax.lax.stop_gradient(constant_error_B),
        "cross_entropy": ce_B,
        "correct_actions": (logits_BxTxV.argmax(-1) == actions_BxT).sum(1),
    }
    return loss_B.mean(), terms


def _l2(x: jax.Array) -> jax.Array:
    """Euclidean norm over the last axis, with a finite gradient at zero."""
    return jnp.sqrt(jnp.sum(jnp.square(x), -1) + 1e-12)
