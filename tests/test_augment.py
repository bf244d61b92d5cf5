"""Augmentation changes a window's appearance, never what differs between its frames."""

import jax
import numpy as np
import pytest
from tiny import tiny_config

from plate_jax import steps
from plate_jax.augment import GAIN, OFFSET, SHADE, TONE_KNOTS, augment_features, augment_windows
from plate_jax.models import make_model


def dots(batch=16, frames=3, size=24):
    """Frame n of window b: black with one white pixel at (8 + n, 8 + b % 5)."""
    obs = np.zeros((batch, frames, size, size, 3), np.uint8)
    for b in range(batch):
        for n in range(frames):
            obs[b, n, 8 + n, 8 + b % 5] = 255
    return obs


def bright_pixels(frame):
    return np.argwhere(frame.max(-1) > 200)


def test_no_augmentation_is_the_identity():
    obs = dots()
    np.testing.assert_array_equal(augment_windows(obs, jax.random.key(0), shift=0, colour=False), obs)


def test_a_shift_moves_every_frame_of_a_window_alike_and_within_bounds():
    obs, shift = dots(), 4
    out = np.asarray(augment_windows(obs, jax.random.key(1), shift=shift, colour=False))
    offsets = set()
    for b in range(len(obs)):
        moves = [tuple(bright_pixels(out[b, n])[0] - bright_pixels(obs[b, n])[0]) for n in range(obs.shape[1])]
        assert len(set(moves)) == 1, f"window {b}: frames moved differently {moves}"
        assert max(map(abs, moves[0])) <= shift
        offsets.add(moves[0])
    assert len(offsets) > 4  # windows get different shifts


def test_colour_is_one_transform_per_window_within_its_ranges():
    rng = np.random.default_rng(0)
    frame = rng.integers(60, 200, (8, 1, 10, 10, 3)).astype(np.uint8)
    obs = np.repeat(frame, 3, axis=1)  # identical frames stay identical
    out = np.asarray(augment_windows(obs, jax.random.key(2), shift=0, colour=True))
    np.testing.assert_array_equal(out[:, 0], out[:, 1])
    np.testing.assert_array_equal(out[:, 0], out[:, 2])
    assert out.min() >= 0 and out.max() <= 255
    for b in range(len(obs)):  # each output channel is an affine map of one input channel, in range
        x, y = obs[b, 0].reshape(-1, 3).astype(np.float64), out[b, 0].reshape(-1, 3)
        for c in range(3):
            inside = (y[:, c] > 0) & (y[:, c] < 255)  # not clipped
            fits = [np.polyfit(x[inside, source], y[inside, c], 1) for source in range(3)]
            errors = [np.abs(np.polyval(f, x[inside, s]) - y[inside, c]).max() for s, f in enumerate(fits)]
            gain, offset = fits[int(np.argmin(errors))]
            assert min(errors) < 1e-3 and GAIN[0] <= gain <= GAIN[1] and abs(offset) <= OFFSET
    assert not np.allclose(out[0], out[1] * obs[0].mean() / obs[1].mean())  # windows differ


def test_a_tone_curve_is_one_piecewise_linear_map_per_window_and_channel():
    levels = np.arange(256, dtype=np.uint8)
    ramp = np.broadcast_to(levels[:, None, None], (256, 2, 3))  # every level in every channel, twice
    obs = np.broadcast_to(ramp, (8, 3, 256, 2, 3))  # 8 windows of 3 identical frames
    out = np.asarray(augment_windows(obs, jax.random.key(5), shift=0, colour=False, tone=True), np.float64)
    np.testing.assert_array_equal(out[:, 0], out[:, 1])  # one map for every frame of a window
    np.testing.assert_array_equal(out[..., 0, :], out[..., 1, :])  # a pixel's value depends on its level alone
    assert out.min() >= 0 and out.max() <= 255
    knots = np.linspace(0, 255, TONE_KNOTS)
    between = ~np.isin(levels[1:-1], np.floor(knots)) & ~np.isin(levels[1:-1], np.ceil(knots))
    for b in range(len(obs)):
        for c in range(3):
            curve = out[b, 0, :, 0, c]
            bends = np.abs(np.diff(curve, 2))  # zero away from the knots: linear between them
            assert bends[between].max() < 1e-3, f"window {b}, channel {c} bends between knots"
    assert not np.allclose(out[:, 0, :, 0], levels[None, :, None])  # not the identity
    assert not np.allclose(out[0], out[1])  # windows differ
    dark_to_light = (out[:, 0, 0, 0] > out[:, 0, 255, 0]).any()  # some curve maps black above white
    assert dark_to_light


def test_a_shadow_darkens_one_half_plane_of_each_window_by_one_factor():
    obs = np.full((32, 3, 24, 24, 3), 200, np.uint8)
    out = np.asarray(augment_windows(obs, jax.random.key(6), shift=0, colour=False, shadow=True), np.float64)
    factors = set()
    for b in range(len(obs)):
        ratio = out[b] / 200.0
        np.testing.assert_array_equal(ratio, np.broadcast_to(ratio[:1, ..., :1], ratio.shape))  # frames, channels
        values = np.unique(ratio)
        assert len(values) == 2 and values[1] == 1.0 and SHADE[0] <= values[0] <= SHADE[1]
        factors.add(values[0])
        dark = ratio[0, ..., 0] < 1
        assert 0.15 < dark.mean() < 0.85, f"window {b}: one side holds {dark.mean():.0%} of the frame"
        for line in (*dark, *dark.T):  # a half-plane meets each row and column in one run that reaches an edge
            runs = np.flatnonzero(np.diff(line.astype(int)))
            assert len(runs) <= 1, f"window {b}: the shadow is not a half-plane"
    assert len(factors) == len(obs)  # windows differ


@pytest.mark.parametrize(
    "shift, colour, tone, shadow",
    [(3, False, False, False), (0, True, False, False), (3, True, False, False), (0, False, True, False),
     (0, False, False, True)],
)  # fmt: skip
def test_same_key_same_windows(shift, colour, tone, shadow):
    obs = dots()
    transform = dict(shift=shift, colour=colour, tone=tone, shadow=shadow)
    a = augment_windows(obs, jax.random.key(3), **transform)
    np.testing.assert_array_equal(a, augment_windows(obs, jax.random.key(3), **transform))
    assert not np.array_equal(a, augment_windows(obs, jax.random.key(4), **transform))


def test_augmenting_feature_vectors_is_refused(tmp_path):
    config = tiny_config(tmp_path, **{"train.augment_shift": 2})
    model = make_model(config, num_actions=10)
    with pytest.raises(ValueError, match=r"apply to image observations \[height, width, channels\]; these are \(16,\)"):
        steps.create_train_state(config, model, (16,), np.float32, jax.random.key(0))


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"train.action_dropout": 1.0}, r"config.train.action_dropout must lie in \[0, 1\), got 1.0"),
        ({"train.action_dropout": 0.5, "model.kind": "ddn"}, r"action_dropout applies to PlaTe"),
    ],
)
def test_bad_action_dropout_is_refused(tmp_path, overrides, message):
    config = tiny_config(tmp_path, **overrides)
    with pytest.raises(ValueError, match=message):
        steps.create_train_state(config, make_model(config, num_actions=10), (16,), np.float32, jax.random.key(0))


def test_action_dropout_hides_previous_actions_at_its_rate_in_the_train_step(tmp_path, monkeypatch):
    config = tiny_config(tmp_path, **{"train.action_dropout": 0.25})
    model = make_model(config, num_actions=10)
    state = steps.create_train_state(config, model, (16,), np.float32, jax.random.key(0))
    seen = []

    def apply_fn(variables, obs, actions, *, hidden_actions_BxT, **kwargs):
        seen.append(hidden_actions_BxT)
        return model.apply(variables, obs, actions, hidden_actions_BxT=hidden_actions_BxT, **kwargs)

    batch = {"obs": np.ones((512, 4, 16), np.float32), "actions": np.zeros((512, 3), np.int32)}
    steps.train_step(state.replace(apply_fn=apply_fn), batch, jax.random.key(1))
    (hidden,) = seen
    assert hidden.shape == (512, 3) and float(hidden.mean()) == pytest.approx(0.25, abs=0.03)


def test_feature_noise_is_relative_to_each_observation_and_dropout_keeps_the_mean():
    obs = np.concatenate([np.ones((256, 2, 1000)), 50 * np.ones((256, 2, 1000))], 1)  # two scales
    obs[:, :, ::2] *= -1  # standard deviation 1 and 50
    noisy = np.asarray(augment_features(obs, jax.random.key(0), noise=0.5, dropout=0.0))
    spread = (noisy - obs).std((0, 2))
    np.testing.assert_allclose(spread, [0.5, 0.5, 25, 25], rtol=0.02)
    dropped = np.asarray(augment_features(np.abs(obs), jax.random.key(1), noise=0.0, dropout=0.25))
    assert (dropped == 0).mean() == pytest.approx(0.25, abs=0.01)
    np.testing.assert_allclose(dropped.mean((0, 2)), np.abs(obs).mean((0, 2)), rtol=0.02)
