"""The read-outs of the actions from (o_1, o_g): ridge against a direct solve, both on problems with known answers."""

import numpy as np
import pytest

from plate_jax import readouts
from plate_jax.data.pipeline import PlanningSet


def linear_world(n, *, num_actions=5, horizon=2, dim=12, noise=0.3, seed=0):
    """Windows whose o_1 and o_g are noisy linear codes of the plan: a_t is readable from (o_1, o_g)."""
    codes = np.random.default_rng(99).standard_normal((horizon, num_actions, 2 * dim))  # the same for every draw
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, num_actions, (n, horizon)).astype(np.int32)
    x = sum(codes[t][actions[:, t]] for t in range(horizon)) + noise * rng.standard_normal((n, 2 * dim))
    obs = np.zeros((n, horizon + 1, dim), np.float32)
    obs[:, 0], obs[:, -1] = x[:, :dim], x[:, dim:]
    return PlanningSet(
        obs=obs, actions=actions, task=np.zeros(n, np.int32), video=np.arange(n, dtype=np.int32),
        action_names=tuple(f"a{i}" for i in range(num_actions)), task_names=("t",),
        video_names=tuple(f"v{i}" for i in range(n)),
    )  # fmt: skip


@pytest.mark.parametrize("n", [30, 400])  # fewer windows than features (the dual solve) and more (the primal)
def test_ridge_is_the_closed_form_solution_and_alpha_is_chosen_on_validation(n):
    train, val = linear_world(n), linear_world(200, seed=1)
    readout, alpha, val_sr = readouts.fit_ridge(train, val, (1e-3, 0.1, 100.0))
    assert alpha == max(sorted(val_sr, reverse=True), key=val_sr.get) and set(val_sr) == {1e-3, 0.1, 100.0}
    x = np.concatenate([train.obs[:, 0], train.obs[:, -1]], 1).astype(np.float64)
    mean, scale = x.mean(0), x.std(0) + 1e-6
    z = (x - mean) / scale
    y = np.eye(5)[train.actions].reshape(n, -1)
    kernel = np.linalg.solve(z.T @ z + alpha * n * np.eye(z.shape[1]), z.T @ (y - y.mean(0)))
    np.testing.assert_allclose(readout.params["kernel"], kernel, rtol=1e-3, atol=1e-5)
    np.testing.assert_allclose(readout.params["bias"], y.mean(0), rtol=1e-6)
    if n == 400:  # enough windows: the plans are read out
        assert val_sr[alpha] > 0.9


def test_mlp_learns_the_plans_and_stops_early():
    train, val, test = linear_world(600), linear_world(200, seed=1), linear_world(200, seed=2)
    readout, history = readouts.fit_mlp(train, val, hidden=64, dropout=0.0, max_epochs=60, patience=5)
    assert len(history) < 60  # stopped: 5 epochs without a better validation SR
    assert max(history) == history[int(np.argmax(history))] and len(history) - 1 - int(np.argmax(history)) == 5
    assert (readout.plans(test) == test.actions).all(1).mean() > 0.8


def test_images_are_area_averaged_before_the_read_out():
    images = np.zeros((1, 32, 32, 3), np.uint8)
    images[0, :2, :2, 0] = 255  # one 2x2 block of the first 16x16 cell
    features = np.asarray(readouts.endpoint_features(images, images))
    assert features.shape == (1, 2 * 16 * 16 * 3)
    assert features[0, 0] == pytest.approx(1.0) and features[0, 1:768].max() == 0.0


def task_world(n, seed):
    """linear_world with the task the first action's parity (3 tasks: even first action, odd, and a task no
    window has), so the task is readable from (o_1, o_g)."""
    windows = linear_world(n, seed=seed)
    task = (windows.actions[:, 0] % 2).astype(np.int32)
    return PlanningSet(windows.obs, windows.actions, task, windows.video, windows.action_names, ("even", "odd", "none"),
                       windows.video_names)  # fmt: skip


def test_the_task_classifier_reads_the_task_and_its_probabilities_are_calibrated_on_validation():
    train, val, test = task_world(400, 0), task_world(200, 1), task_world(200, 2)
    classifier, chosen = readouts.fit_task_classifier(train, val, (1e-3, 0.1, 10.0))
    log_probs = classifier.log_probs_of(test)
    assert log_probs.shape == (200, 3) and np.allclose(np.exp(log_probs).sum(1), 1, atol=1e-5)
    assert (log_probs.argmax(1) == test.task).mean() > 0.9
    assert chosen["temperature"] in readouts.metrics.TEMPERATURES and chosen["alpha"] in (1e-3, 0.1, 10.0)
    allowed = readouts.task_actions(train)
    assert allowed[0, [0, 2, 4]].all() and allowed[1, [1, 3]].all() and not allowed[2].any()
    assert all(allowed[t, a].all() for t, a in zip(train.task, train.actions, strict=True))  # every training plan
