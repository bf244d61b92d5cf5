"""Training: multi-device equals single-device, runs are deterministic, resumes are exact, kills lose nothing."""

import functools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import chex
import jax
import numpy as np
import pytest
from tiny import TINY, final_params, tiny_config

from plate_jax import evaluation, steps, training
from plate_jax.data import load_datasets
from plate_jax.data.pipeline import batches, device_split
from plate_jax.models import make_model
from plate_jax.steps import create_train_states
from plate_jax.workdir import check_model, record_config, recorded_config

ROOT = Path(__file__).resolve().parents[1]


def test_two_devices_match_one_device(cache_dir):
    config = tiny_config(cache_dir, **{"model.plate.dropout": 0.0})
    data = load_datasets(config.data)
    model = make_model(config, data.train.num_actions)
    state = steps.create_train_state(config, model, data.train.obs_shape, np.float32, jax.random.key(0))
    rng = jax.random.key(1)
    single = jax.jit(steps.train_step)
    multi = jax.pmap(
        lambda s, b, r: steps.train_step(s, b, r, axis_name="batch"), axis_name="batch", in_axes=(0, 0, None)
    )
    one, two = state, jax.tree.map(lambda x: np.stack([np.asarray(x)] * 2), state)
    for batch in list(batches(data.train, 8, seed=0, epoch=0))[:4]:
        one, sums_one = single(one, batch, rng)
        two, sums_two = multi(two, device_split(batch, 2), rng)
        np.testing.assert_allclose(sums_two["loss"][0], sums_one["loss"], rtol=1e-5)
    chex.assert_trees_all_close(jax.tree.map(lambda x: x[0], two.params), one.params, rtol=1e-4, atol=1e-6)


def test_train_and_evaluate_writes_its_workdir(tiny_run):
    workdir, results = tiny_run
    assert (workdir / "config.json").exists() and list((workdir / "tensorboard").iterdir())
    on_disk = json.loads((workdir / "train_results.json").read_text())
    assert on_disk["best_step"] == results["best_step"] and set(on_disk["test"]) >= {"sr", "accuracy", "miou"}
    lines = [json.loads(line) for line in (workdir / "metrics.jsonl").read_text().splitlines()]
    val = [line for line in lines if line["split"] == "val"]
    assert [line["step"] for line in val] == [2 * results["steps_per_epoch"], 4 * results["steps_per_epoch"]]
    best_sr = {line["step"]: line["sr"] for line in val}[results["best_step"]]
    assert best_sr == max(line["sr"] for line in val)  # chosen on validation
    train = [line for line in lines if line["split"] == "train"]
    assert train[-1]["loss"] < train[0]["loss"]


def test_the_recorded_config_reads_back_as_the_config_trained(tiny_run, cache_dir, tmp_path):
    recorded = recorded_config(tiny_run[0])
    assert recorded.to_dict() == tiny_config(cache_dir).to_dict()  # tuples stay tuples (a list is not equal to one)
    assert isinstance(recorded.eval.beam_sizes, tuple)
    with pytest.raises(FileNotFoundError, match="holds no training run"):
        recorded_config(tiny_run[0] / "checkpoints")
    truncated = tmp_path / "truncated"
    truncated.mkdir()
    (truncated / "config.json").write_text((tiny_run[0] / "config.json").read_text()[:50])
    with pytest.raises(ValueError, match=r"truncated/config.json is not valid JSON \(.*line"):
        recorded_config(truncated)


def test_a_field_added_since_a_run_was_recorded_reads_as_its_default(tiny_run, cache_dir, tmp_path):
    older = json.loads((tiny_run[0] / "config.json").read_text())
    del older["train"]["action_dropout"]  # as a run recorded before the field existed
    (tmp_path / "config.json").write_text(json.dumps(older))
    assert recorded_config(tmp_path).train.action_dropout == 0.0
    record_config(tiny_config(cache_dir), tmp_path)  # the older run resumes under today's config
    with pytest.raises(ValueError, match=r"config.train.action_dropout=0.5 but .*config.json has 0.0"):
        record_config(tiny_config(cache_dir, **{"train.action_dropout": 0.5}), tmp_path)


def test_same_config_and_seed_give_identical_metrics(tiny_run, cache_dir, tmp_path):
    workdir, _ = tiny_run
    training.train_and_evaluate(tiny_config(cache_dir), tmp_path)
    assert (tmp_path / "metrics.jsonl").read_text() == (workdir / "metrics.jsonl").read_text()


def test_stop_and_resume_equals_a_tiny_run(tiny_run, cache_dir, tmp_path):
    training.train_and_evaluate(tiny_config(cache_dir, **{"train.num_epochs": 2}), tmp_path)
    training.train_and_evaluate(tiny_config(cache_dir), tmp_path)
    chex.assert_trees_all_equal(final_params(tmp_path), final_params(tiny_run[0]))
    assert (tmp_path / "metrics.jsonl").read_text() == (tiny_run[0] / "metrics.jsonl").read_text()


def test_a_different_config_is_refused_on_an_existing_workdir(tiny_run, cache_dir):
    with pytest.raises(ValueError, match=r"holds a run with a different config: config.model.plate.num_layers=3 but"):
        training.train_and_evaluate(tiny_config(cache_dir, **{"model.plate.num_layers": 3}), tiny_run[0])


def test_evaluation_checks_only_the_fields_of_the_checkpoints_model(cache_dir, tmp_path):
    ddn = lambda **overrides: tiny_config(cache_dir, **{"model.kind": "ddn", **overrides})  # noqa: E731
    record_config(ddn(), tmp_path)
    check_model(ddn(**{"model.plate.goal_input": True, "train.action_dropout": 0.5}), tmp_path)  # DDN has no tokens
    for field, value in [("model.ddn.hidden", 8), ("model.encoder.state_dim", 7), ("data.horizon", 4)]:
        with pytest.raises(ValueError, match=rf"does not match the checkpoint's model: config.{field}={value} but"):
            check_model(ddn(**{field: value}), tmp_path)
    with pytest.raises(ValueError, match=r"config.model.kind='plate' but"):
        check_model(tiny_config(cache_dir), tmp_path)


def test_non_finite_loss_stops_and_keeps_the_last_good_checkpoint(cache_dir, tmp_path, monkeypatch):
    training.train_and_evaluate(tiny_config(cache_dir, **{"train.num_epochs": 2}), tmp_path)
    good = final_params(tmp_path)
    real_step = training.seeds_step

    def poisoned(states, batch, rngs, **options):
        states, sums = real_step(states, batch, rngs, **options)
        return states, {**sums, "loss": sums["loss"] * np.nan}

    monkeypatch.setattr(training, "seeds_step", poisoned)
    with pytest.raises(training.TrainingDiverged, match=r"non-finite in epoch 3 .* last good checkpoint is step"):
        training.train_and_evaluate(tiny_config(cache_dir), tmp_path)
    chex.assert_trees_all_equal(final_params(tmp_path), good)


def test_seed_chunks_compute_the_vmapped_step(cache_dir):
    """train.seed_chunk = k trains the S seeds k at a time inside the one jitted step (one at a time for k = 1, a
    chunk of two and a remainder of one for k = 2 of 3 seeds): the states and sums of all S vmapped at once."""
    config = tiny_config(cache_dir, **{"train.num_seeds": 3, "model.plate.num_layers": 1})
    model = make_model(config, 10)
    states = create_train_states(config, model, (16,), np.float32)
    _, keys = steps.seed_keys(config)
    rng = np.random.default_rng(0)
    batch = {"obs": rng.standard_normal((3, 8, 4, 16), np.float32),
             "actions": rng.integers(0, 10, (3, 8, 3), dtype=np.int32)}  # fmt: skip
    step = {k: functools.partial(steps.seeds_step, chunk=k) for k in (0, 1, 2)}
    vmapped = jax.jit(step[0])(states, batch, keys)
    for k in (1, 2):
        chunked = jax.jit(step[k])(states, batch, keys)
        chex.assert_trees_all_close(chunked[0].params, vmapped[0].params, atol=1e-6)
        chex.assert_trees_all_close(chunked[1], vmapped[1], rtol=1e-5)


@pytest.mark.parametrize("num_seeds", [1, 2])
def test_a_fresh_state_with_the_moving_average_can_be_donated(cache_dir, num_seeds):
    """create_train_states with train.ema_decay gives the average its own buffers: the jitted step that donates the
    state (training's, the benchmarks') takes it, and the first step moves the average toward the new parameters."""
    config = tiny_config(cache_dir, **{"train.num_seeds": num_seeds, "train.ema_decay": 0.9})
    model = make_model(config, 10)
    states = create_train_states(config, model, (16,), np.float32)
    initial = jax.device_get(states.params)
    _, keys = steps.seed_keys(config)
    rng = np.random.default_rng(0)
    shape = (num_seeds, 8) if num_seeds > 1 else (8,)
    batch = {"obs": rng.standard_normal((*shape, 4, 16), np.float32),
             "actions": rng.integers(0, 10, (*shape, 3), dtype=np.int32)}  # fmt: skip
    stepped, _ = jax.jit(steps.seeds_step, donate_argnums=0)(states, batch, keys)
    decay = 2 / 11  # (1 + step) / (10 + step) after the first step
    expected = jax.tree.map(lambda p0, p1: p0 + (1 - decay) * (p1 - p0), initial, jax.device_get(stepped.params))
    chex.assert_trees_all_close(stepped.ema_params, expected, rtol=1e-5, atol=1e-7)


def test_sigkill_during_a_save_resumes_from_the_last_complete_checkpoint(tiny_run, cache_dir, tmp_path):
    overrides = [f"--config.{k}={v}" for k, v in {**TINY, "data.cache_dir": cache_dir}.items()]
    command = [
        sys.executable,
        "train.py",
        "--config",
        "configs/synthetic_t3.py:plain",
        "--workdir",
        str(tmp_path),
        *overrides,
    ]
    latest = tmp_path / "checkpoints" / "latest"
    env = {**os.environ, "JAX_NUM_CPU_DEVICES": "2"}  # as in this test session, so the runs compare bit for bit
    for _ in range(5):  # a save lasts milliseconds: retry until the kill lands inside one
        process = subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        killed_mid_save, deadline = False, time.monotonic() + 120
        while process.poll() is None and time.monotonic() < deadline:
            partial = [p for p in latest.iterdir() if not p.name.isdigit()] if latest.is_dir() else []
            if partial and any(p.name.isdigit() for p in latest.iterdir()):
                os.kill(process.pid, signal.SIGKILL)
                killed_mid_save = True
                break
            time.sleep(0.001)
        process.wait()
        if killed_mid_save:
            break
        subprocess.run(["rm", "-rf", str(tmp_path / "checkpoints"), str(tmp_path / "config.json")], check=True)
    assert killed_mid_save, "never caught a save in progress"
    complete = max(int(p.name) for p in latest.iterdir() if p.name.isdigit())
    resumed = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert f"resumed from step {complete}" in resumed.stdout
    chex.assert_trees_all_equal(final_params(tmp_path), final_params(tiny_run[0]))


def test_seeds_train_in_one_step_as_they_would_alone(tiny_run, cache_dir, tmp_path):
    """num_seeds = 2: seed 0 is the run of config.seed 0, seed 1 that of config.seed 1, each with its own data order
    (also with seed_chunk = 1, single-seed steps one after another in the one step); one checkpoint holds both, and a
    resumed run ends with the same parameters."""
    two = {"train.num_seeds": 2}
    results = training.train_and_evaluate(tiny_config(cache_dir, **two), tmp_path / "two")
    training.train_and_evaluate(tiny_config(cache_dir, **two, **{"train.num_epochs": 2}), tmp_path / "resumed")
    training.train_and_evaluate(tiny_config(cache_dir, **two), tmp_path / "resumed")
    chex.assert_trees_all_equal(final_params(tmp_path / "resumed"), final_params(tmp_path / "two"))
    training.train_and_evaluate(tiny_config(cache_dir, **{"seed": 1}), tmp_path / "seed1")
    training.train_and_evaluate(tiny_config(cache_dir, **two, **{"train.seed_chunk": 1}), tmp_path / "looped")
    both, alone = final_params(tmp_path / "two"), [final_params(tiny_run[0]), final_params(tmp_path / "seed1")]
    looped = final_params(tmp_path / "looped")
    for s in range(2):
        chex.assert_trees_all_close(steps.seed_slice(both, s), alone[s], atol=1e-5)
        chex.assert_trees_all_close(steps.seed_slice(looped, s), alone[s], atol=1e-5)
    assert len(results["test"]["seeds"]) == 2
    assert results["test"]["sr"] == pytest.approx(np.mean([seed["sr"] for seed in results["test"]["seeds"]]))


def test_the_moving_average_follows_its_decay_and_keeps_parameters_that_did_not_move():
    """average_params after a step: decay (1 + step) / (10 + step) early, ema_decay once that is larger."""
    import jax.numpy as jnp
    import optax

    start = {"w": jnp.array([0.0, 1.0]), "frozen": jnp.array([0.3])}
    state = steps.TrainState.create(apply_fn=None, params=start, tx=optax.sgd(1.0), ema_decay=0.9, ema_params=start)
    grads = {"w": jnp.array([1.0, -1.0]), "frozen": jnp.array([0.0])}
    for step, decay in [(0, 2 / 11), (1000, 0.9)]:
        moved = steps.average_params(state.replace(step=step).apply_gradients(grads=grads))
        expected = np.array([0.0, 1.0]) + (1 - decay) * np.array([-1.0, 1.0])
        np.testing.assert_allclose(moved.ema_params["w"], expected, rtol=1e-6)
        assert float(moved.ema_params["frozen"][0]) == np.float32(0.3)
        chex.assert_trees_all_equal(moved.planning_params, moved.ema_params)
    assert steps.average_params(state.replace(ema_params=None)).planning_params is start


def test_the_moving_average_trains_as_without_it_resumes_exactly_and_is_what_is_planned_with(
    tiny_run, cache_dir, tmp_path
):
    """train.ema_decay leaves the trained parameters those of the run without it; a resumed run ends with the same
    average; validation, the results and load_planner plan with the average."""
    from plate_jax import load_planner
    from plate_jax.checkpointing import Checkpoints

    ema = {"train.ema_decay": 0.5}
    results = training.train_and_evaluate(tiny_config(cache_dir, **ema), tmp_path / "ema")
    training.train_and_evaluate(tiny_config(cache_dir, **ema, **{"train.num_epochs": 2}), tmp_path / "resumed")
    training.train_and_evaluate(tiny_config(cache_dir, **ema), tmp_path / "resumed")
    chex.assert_trees_all_equal(final_params(tmp_path / "ema"), final_params(tiny_run[0]))
    checkpoints = [Checkpoints(tmp_path / run / "checkpoints") for run in ("ema", "resumed")]
    (latest, resumed), best = [c.read("latest") for c in checkpoints], checkpoints[0].read("best")
    for c in checkpoints:
        c.close()
    chex.assert_trees_all_equal(resumed["ema_params"], latest["ema_params"])
    difference = jax.tree.map(lambda a, b: np.abs(a - b).max(), latest["ema_params"], latest["params"])
    assert max(jax.tree.leaves(difference)) > 1e-3  # the average is not the parameters
    chex.assert_trees_all_equal(load_planner(tmp_path / "ema").variables["params"], best["ema_params"])
    config = tiny_config(cache_dir)  # no average: validate plans with the parameters it is given
    data = load_datasets(config.data)
    model = make_model(config, data.train.num_actions)
    state = create_train_states(config, model, data.train.obs_shape, data.train.obs.dtype)
    averaged = training.validate(state.replace(params=best["ema_params"]), model, data.test, 1024)
    assert averaged == pytest.approx(results["test"])
    assert training.validate(state.replace(params=best["params"]), model, data.test, 1024)["loss"] != averaged["loss"]
    raw = evaluation.restore(config, model, data, tmp_path / "ema", "best")  # ema_decay 0: the trained parameters
    chex.assert_trees_all_equal(raw.planning_params, best["params"])
    with pytest.raises(ValueError, match="holds no moving average"):
        evaluation.restore(tiny_config(cache_dir, **ema), model, data, tiny_run[0], "best")
