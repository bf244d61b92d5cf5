"""PlaTe's loss against a hand computation, and where the state target's gradient goes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from plate_jax.losses import plate_loss


def test_loss_by_hand():
    states = jnp.array([[[0.0, 0.0], [3.0, 4.0], [0.0, 1.0]]])  # s_1, s_2, s_3
    next_states = jnp.array([[[0.0, 0.0], [0.0, 1.0]]])  # predictions of s_2 (off by 5) and s_3 (exact)
    logits = jnp.log(jnp.array([[[0.5, 0.25, 0.25], [0.1, 0.8, 0.1]]]))
    actions = jnp.array([[0, 1]])
    loss, terms = plate_loss(states, next_states, logits, actions, state_weight=2.0, action_weight=1.0)
    expected_ce = -np.log(0.5) - np.log(0.8)
    np.testing.assert_allclose(terms["state_error"], [5.0], rtol=1e-5)
    np.testing.assert_allclose(terms["cross_entropy"], [expected_ce], rtol=1e-5)
    np.testing.assert_allclose(loss, 2 * 5.0 + expected_ce, rtol=1e-5)
    assert terms["correct_actions"].tolist() == [2]


def test_state_target_gradient_switch():
    states = jnp.ones((2, 3, 4))
    next_states = jnp.zeros((2, 2, 4))
    logits, actions = jnp.zeros((2, 2, 5)), jnp.zeros((2, 2), jnp.int32)

    def grad_wrt_states(flag):
        return jax.grad(lambda s: plate_loss(s, next_states, logits, actions, state_target_gradient=flag)[0])(states)

    assert np.abs(grad_wrt_states(False)).max() == 0
    g = grad_wrt_states(True)
    assert np.abs(g[:, 1:]).min() > 0 and np.abs(g[:, 0]).max() == 0  # s_1 is never a target


def test_label_smoothing_changes_the_loss_not_the_reported_cross_entropy():
    states = jnp.zeros((1, 2, 2))
    logits = jnp.log(jnp.array([[[0.7, 0.2, 0.1]]]))
    actions = jnp.array([[0]])
    plain, terms = plate_loss(states, states[:, 1:], logits, actions, state_weight=0.0)
    smoothed, smoothed_terms = plate_loss(states, states[:, 1:], logits, actions, state_weight=0.0, label_smoothing=0.3)
    targets = np.array([0.7 + 0.1, 0.1, 0.1])  # 1 - 0.3, plus 0.3 spread over the 3 actions
    assert float(plain) == pytest.approx(-np.log(0.7), rel=1e-5)
    assert float(smoothed) == pytest.approx(-(targets * np.log([0.7, 0.2, 0.1])).sum(), rel=1e-5)
    assert float(smoothed_terms["cross_entropy"][0]) == pytest.approx(float(terms["cross_entropy"][0]))
