"""The planning transformer: causal, cached decoding equals the full pass, both encoders."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from plate_jax.models import EncoderConfig, PlanningTransformer
from plate_jax.models.encoders import StateEncoder, chromaticity, fit_whitening, make_encoder, spatial_softmax
from plate_jax.models.plate import init_cache

MODEL = PlanningTransformer(num_actions=7, max_len=4, d_model=32, num_layers=2, num_heads=4, mlp_dim=64, dropout=0.0)


@pytest.fixture(scope="module")
def setup():
    obs = jax.random.normal(jax.random.key(0), (3, 5, 10))
    actions = jnp.array([[1, 2, 3, 4], [0, 0, 0, 0], [6, 5, 4, 3]])
    return obs, actions, MODEL.init(jax.random.key(1), obs, actions)


def test_shapes_and_unit_scale_states(setup):
    obs, actions, params = setup
    states, next_states, logits = MODEL.apply(params, obs, actions)
    assert states.shape == (3, 5, 32) and next_states.shape == (3, 4, 32) and logits.shape == (3, 4, 7)
    np.testing.assert_allclose(states.mean(-1), 0, atol=1e-5)
    np.testing.assert_allclose(states.std(-1), 1, atol=1e-3)


def test_causal_outputs_ignore_later_tokens(setup):
    obs, actions, params = setup
    _, next_a, logits_a = MODEL.apply(params, obs, actions)
    changed_obs = obs.at[:, 2].set(5.0)  # o_3 only enters tokens 3 onwards
    _, next_b, logits_b = MODEL.apply(params, changed_obs, actions.at[:, 2].set(6))  # a_3 enters token 4
    np.testing.assert_allclose(logits_a[:, :2], logits_b[:, :2], atol=1e-5)
    np.testing.assert_allclose(next_a[:, :2], next_b[:, :2], atol=1e-5)
    assert not np.allclose(logits_a[:, 2:], logits_b[:, 2:])


def test_hidden_previous_actions_are_fed_as_the_bos_vector(setup):
    obs, actions, params = setup
    hidden = jnp.zeros_like(actions, bool).at[:, 2].set(True)  # a_2 (fed to position 3) hidden
    _, next_hidden, logits_hidden = MODEL.apply(params, obs, actions, hidden_actions_BxT=hidden)
    _, next_other, logits_other = MODEL.apply(params, obs, actions.at[:, 1].set(5), hidden_actions_BxT=hidden)
    np.testing.assert_allclose(logits_hidden[:, 2], logits_other[:, 2], atol=1e-5)  # what a_2 was no longer matters
    np.testing.assert_allclose(next_hidden[:, 2], next_other[:, 2], atol=1e-5)
    _, _, logits_shown = MODEL.apply(params, obs, actions)
    np.testing.assert_allclose(logits_hidden[:, :2], logits_shown[:, :2], atol=1e-5)  # earlier positions unchanged
    assert not np.allclose(logits_hidden[:, 2], logits_shown[:, 2])


@pytest.mark.parametrize("goal_input, state_sees_action", [(False, False), (True, False), (True, True)])
def test_cached_decoding_equals_the_full_pass(setup, goal_input, state_sees_action):
    obs, actions, _ = setup
    model = MODEL.clone(goal_input=goal_input, state_sees_action=state_sees_action)
    params = model.init(jax.random.key(1), obs, actions)
    states, next_full, logits_full = model.apply(params, obs, actions)
    prev = jnp.concatenate([jnp.full((3, 1), -1), actions[:, :-1]], 1)
    cache, logits, nexts = init_cache(model, 3), [], []
    for t in range(4):
        hidden_t, logits_t, cache = model.apply(
            params, states[:, t : t + 1], prev[:, t : t + 1], states[:, -1], index=t, cache=cache, method=model.step
        )
        logits.append(logits_t)
        nexts.append(model.apply(params, hidden_t, actions[:, t : t + 1], method=model.next_state))
    np.testing.assert_allclose(jnp.concatenate(logits, 1), logits_full, atol=1e-5)
    np.testing.assert_allclose(jnp.concatenate(nexts, 1), next_full, atol=1e-5)


@pytest.mark.parametrize("state_sees_action", [False, True])
def test_planning_steps_predict_the_state_after_each_action(setup, state_sees_action):
    """plan_step's next state for action v is the teacher-forced pass's s_hat_2 when a_1 = v: one state for every
    action with the action-blind head, a different one per action when the state head sees a_t."""
    obs, actions, _ = setup
    model = MODEL.clone(goal_input=True, state_sees_action=state_sees_action)
    params = model.init(jax.random.key(1), obs, actions)
    start_S, carry = model.apply(params, obs[0, 0], obs[0, -1], 1, 4, method=model.plan_start)
    _, next_1xVxS, _ = model.apply(params, start_S[None], jnp.full((1,), -1), 0, carry, method=model.plan_step)
    for v in (0, 3, 6):
        _, next_full, _ = model.apply(params, obs[:1], actions[:1].at[0, 0].set(v))
        np.testing.assert_allclose(next_1xVxS[0, v], next_full[0, 0], atol=1e-5)
    assert np.allclose(next_1xVxS[0, 0], next_1xVxS[0, 3]) != state_sees_action


def test_the_goal_state_enters_every_token_only_with_goal_input(setup):
    obs, actions, _ = setup
    states, prev = (
        jax.random.normal(jax.random.key(2), (3, 4, 32)),
        jnp.concatenate([jnp.full((3, 1), -1), actions[:, :-1]], 1),
    )
    goals = jax.random.normal(jax.random.key(3), (2, 3, 32))
    for goal_input in (False, True):
        model = MODEL.clone(goal_input=goal_input)
        params = model.init(jax.random.key(1), obs, actions)
        (hidden_a, logits_a, _), (hidden_b, logits_b, _) = (
            model.apply(params, states, prev, g, method=model.step) for g in goals
        )
        assert np.allclose(logits_a, logits_b) != goal_input and np.allclose(hidden_a, hidden_b) != goal_input


def test_state_encoder_is_a_layer_norm_and_dense_on_the_concatenated_pair():
    """The folded, goal-once encoder computes LayerNorm(o_t), LayerNorm(o_g) (shared scale and offset), then one
    Dense over their concatenation, then LeakyReLU, Dense and unit scaling."""
    encoder = StateEncoder(hidden=6, state_dim=4)
    obs, goal = jax.random.normal(jax.random.key(0), (2, 3, 5)) * 3 + 1, jax.random.normal(jax.random.key(1), (2, 5))
    params = encoder.init(jax.random.key(2), obs, goal)["params"]
    keys = jax.random.split(jax.random.key(3), 2)
    params = {
        **params,
        "input_scale": 1 + jax.random.normal(keys[0], (5,)),
        "input_offset": jax.random.normal(keys[1], (5,)),
    }
    p = jax.tree.map(np.asarray, params)

    def norm(x):
        x = (x - x.mean(-1, keepdims=True)) / np.sqrt(x.var(-1, keepdims=True) + 1e-6)
        return x * p["input_scale"] + p["input_offset"]

    pair = np.concatenate([norm(np.asarray(obs)), np.broadcast_to(norm(np.asarray(goal))[:, None], obs.shape)], -1)
    h = pair @ np.concatenate([p["obs_kernel"], p["goal_kernel"]]) + p["bias"]
    s = np.where(h > 0, h, 0.01 * h) @ p["Dense_0"]["kernel"] + p["Dense_0"]["bias"]
    expected = (s - s.mean(-1, keepdims=True)) / np.sqrt(s.var(-1, keepdims=True) + 1e-6)
    np.testing.assert_allclose(encoder.apply({"params": params}, obs, goal), expected, atol=1e-4)


def test_whitening_gives_the_top_principal_components_with_unit_variance():
    rng = np.random.default_rng(0)
    directions = np.linalg.qr(rng.standard_normal((6, 6)))[0]  # orthonormal columns, variances 25, 4, 1, 0.01 ...
    x = (rng.standard_normal((4000, 6)) * [5, 2, 1, 0.1, 0.1, 0.1]) @ directions.T + 3
    fitted = fit_whitening(x.astype(np.float32), 3)
    z = (x - fitted["whitening_mean"]) @ fitted["whitening_basis"]
    np.testing.assert_allclose(np.cov(z.T, bias=True), np.eye(3), atol=1e-4)
    basis = fitted["whitening_basis"]
    cosines = np.abs(basis.T @ directions[:, :3]) / np.linalg.norm(basis, axis=0)
    np.testing.assert_allclose(np.diag(cosines), 1, atol=1e-3)  # the three directions of most variance, in order
    with pytest.raises(ValueError, match=r"whiten=7 must lie in 1..6"):
        fit_whitening(x, 7)


def test_the_whitened_encoder_projects_then_scales_and_the_projection_gets_no_gradient():
    encoder = StateEncoder(hidden=6, state_dim=4, whiten=3)
    obs, goal = jax.random.normal(jax.random.key(0), (2, 3, 5)), jax.random.normal(jax.random.key(1), (2, 5))
    params = encoder.init(jax.random.key(2), obs, goal)["params"]
    assert params["whitening_basis"].shape == (5, 3) and params["input_scale"].shape == (3,)
    params = {**params, **fit_whitening(np.asarray(jax.random.normal(jax.random.key(3), (50, 5))), 3)}
    p = jax.tree.map(np.asarray, params)
    project = lambda x: (np.asarray(x) - p["whitening_mean"]) @ p["whitening_basis"] * p["input_scale"]  # noqa: E731
    h = project(obs) @ p["obs_kernel"] + (project(goal) @ p["goal_kernel"])[:, None] + p["bias"]
    s = np.where(h > 0, h, 0.01 * h) @ p["Dense_0"]["kernel"] + p["Dense_0"]["bias"]
    expected = (s - s.mean(-1, keepdims=True)) / np.sqrt(s.var(-1, keepdims=True) + 1e-6)
    np.testing.assert_allclose(encoder.apply({"params": params}, obs, goal), expected, atol=1e-4)
    grads = jax.grad(lambda q: encoder.apply({"params": q}, obs, goal).sum())(params)
    assert not np.any(grads["whitening_basis"]) and not np.any(grads["whitening_mean"])
    capped = StateEncoder(hidden=6, state_dim=4, whiten=99).init(jax.random.key(2), obs, goal)["params"]
    assert capped["whitening_basis"].shape == (5, 5)  # at most the observation's width
    with pytest.raises(ValueError, match="whiten applies to feature vectors"):
        make_encoder(EncoderConfig(kind="conv", whiten=3))


@pytest.mark.parametrize("keypoints", [0, 5])
def test_image_encoder(keypoints):
    model = PlanningTransformer(
        num_actions=7, max_len=3, encoder=EncoderConfig("conv", keypoints=keypoints), d_model=16, num_layers=1,
        num_heads=2,
    )  # fmt: skip
    images = jax.random.randint(jax.random.key(0), (2, 4, 32, 32, 3), 0, 256).astype(jnp.uint8)
    actions = jnp.zeros((2, 3), jnp.int32)
    params = model.init(jax.random.key(1), images, actions)
    states, _, logits = model.apply(params, images, actions)
    assert states.shape == (2, 4, 32) and logits.shape == (2, 3, 7)
    assert not np.allclose(states[:, 0], states[:, 1])
    dense_inputs = params["params"]["state_encoder"]["Dense_0"]["kernel"].shape[0]
    assert dense_inputs == (2 * keypoints if keypoints else 2 * 2 * 32)  # 5 keypoints' (x, y), or the 2x2x32 map


def test_spatial_softmax_is_where_each_channel_fires():
    logits = jnp.zeros((2, 4, 5, 2)).at[0, 3, 1, 0].set(50.0).at[0, 0, 4, 1].set(50.0)  # rows 0..3, columns 0..4
    keypoints = np.asarray(spatial_softmax(logits))
    np.testing.assert_allclose(keypoints[0], [[-0.5, 1.0], [1.0, -1.0]], atol=1e-5)  # (x, y) of the hot cells
    np.testing.assert_allclose(keypoints[1], 0.0, atol=1e-6)  # flat logits: the frame's centre
    with pytest.raises(ValueError, match="keypoints applies to images"):
        make_encoder(EncoderConfig(kind="mlp", keypoints=4))


def test_chromaticity_is_the_colour_over_its_brightness_and_an_encoder_with_it_ignores_a_change_of_light():
    rgb = jnp.array([[0.5, 0.5, 0.5], [0.9, 0.6, 0.3], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(chromaticity(rgb)[0], np.full(3, 0.5 / (0.5 + 1 / 255)), rtol=1e-6)  # grey: ~1
    np.testing.assert_allclose(chromaticity(rgb)[1], [0.9, 0.6, 0.3] / np.float32(0.6 + 1 / 255), rtol=1e-6)
    np.testing.assert_array_equal(chromaticity(rgb)[2], 0.0)  # black stays finite
    images = jax.random.randint(jax.random.key(0), (2, 4, 32, 32, 3), 128, 256).astype(jnp.uint8)
    dimmed = (images.astype(jnp.float32) * 0.5).round().astype(jnp.uint8)  # every surface half as lit
    change = {}
    for chroma in (True, False):
        encoder = make_encoder(EncoderConfig("conv", chromaticity=chroma))
        params = encoder.init(jax.random.key(1), images, images[:, -1])
        bright, dim = (encoder.apply(params, x, x[:, -1]) for x in (images, dimmed))
        change[chroma] = np.abs(bright - dim).max()  # states have unit scale
    assert change[True] < 0.15 < 1.0 < change[False]  # what is left with it: rounding the dimmed images to uint8
    with pytest.raises(ValueError, match="chromaticity applies to images"):
        make_encoder(EncoderConfig(kind="mlp", chromaticity=True))


def test_bad_model_config_is_a_clear_error():
    model = PlanningTransformer(num_actions=3, max_len=2, d_model=30, num_heads=8)
    with pytest.raises(ValueError, match=r"config.model.plate.d_model=30 must be divisible by num_heads=8"):
        model.init(jax.random.key(0), jnp.zeros((1, 3, 4)), jnp.zeros((1, 2), jnp.int32))
