"""Reliability: a kill at any moment (the gap between the latest and best saves included) or a damaged newest
checkpoint resumes to an uninterrupted run's results; configs a run could not finish are refused before any training;
one workdir holds one training at a time; a diverging run says where."""

import dataclasses
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import chex
import orbax.checkpoint as ocp
import pytest
from tiny import final_params, tiny_config

from plate_jax import training
from plate_jax.checkpointing import Checkpoints, UnreadableCheckpoint
from plate_jax.data import load_datasets
from plate_jax.data.pipeline import batches
from plate_jax.steps import first_step
from plate_jax.workdir import WorkdirBusy, workdir_lock

ROOT = Path(__file__).resolve().parents[1]
TIMINGS = ("load_seconds", "train_seconds", "train_samples_per_second")
ENV = {**os.environ, "JAX_PLATFORMS": "cpu", "JAX_NUM_CPU_DEVICES": "2"}  # as this session, so runs compare bit for bit


def results(workdir: Path) -> dict:
    """train_results.json without its timings."""
    saved = json.loads((workdir / "train_results.json").read_text())
    return {key: value for key, value in saved.items() if key not in TIMINGS}


def assert_resumed_as_uninterrupted(workdir: Path, tiny_run) -> None:
    assert results(workdir) == results(tiny_run[0])
    assert (workdir / "metrics.jsonl").read_text() == (tiny_run[0] / "metrics.jsonl").read_text()
    chex.assert_trees_all_equal(final_params(workdir), final_params(tiny_run[0]))


def step_dirs(manager: Path) -> list[str]:
    return sorted(p.name for p in manager.iterdir())


class Killed(BaseException):
    """Stands for the process being killed."""


def test_a_kill_between_the_two_saves_resumes_to_the_uninterrupted_results(cache_dir, tmp_path, monkeypatch):
    """With a validation SR that falls with the step, the first validated step is the best. Killed once latest
    committed it and before best did, the resumed run offers it to best (from latest, with the val_sr recorded
    there) and ends as an uninterrupted run: same best step, train_results.json, metrics and parameters."""
    real_validate, real_save = training.validate_seeds, ocp.CheckpointManager.save
    monkeypatch.setattr(training, "validate_seeds", lambda s, *a: {**real_validate(s, *a), "sr": 1 / first_step(s)})
    uninterrupted = training.train_and_evaluate(tiny_config(cache_dir), tmp_path / "uninterrupted")
    killed_at = uninterrupted["best_step"]
    assert killed_at == 2 * uninterrupted["steps_per_epoch"]  # the first validated step

    def save(manager, step, *args, **kwargs):
        if Path(manager.directory).name == "best" and step == killed_at:
            (Path(manager.directory) / f"{step}.orbax-checkpoint-tmp-0").mkdir(parents=True)  # as a cut save leaves
            raise Killed
        return real_save(manager, step, *args, **kwargs)

    workdir = tmp_path / "killed"
    monkeypatch.setattr(ocp.CheckpointManager, "save", save)
    with pytest.raises(Killed):
        training.train_and_evaluate(tiny_config(cache_dir), workdir)
    monkeypatch.setattr(ocp.CheckpointManager, "save", real_save)
    assert max(int(name) for name in step_dirs(workdir / "checkpoints" / "latest")) == killed_at
    assert step_dirs(workdir / "checkpoints" / "best") == [f"{killed_at}.orbax-checkpoint-tmp-0"]
    training.train_and_evaluate(tiny_config(cache_dir), workdir)
    assert results(workdir) == results(tmp_path / "uninterrupted")
    assert (workdir / "metrics.jsonl").read_text() == (tmp_path / "uninterrupted" / "metrics.jsonl").read_text()


KILL_IN_THE_SAVE_GAP = """
import os, signal, sys, time
from pathlib import Path
import jax
jax.config.update("jax_platforms", "cpu")
jax.config.update("jax_num_cpu_devices", 2)
import orbax.checkpoint as ocp
from tiny import tiny_config
from plate_jax import training
workdir, cache_dir, killed_at = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
real_save = ocp.CheckpointManager.save
def save(manager, step, *args, **kwargs):
    if Path(manager.directory).name == "best" and step == killed_at:
        while not (workdir / "checkpoints" / "latest" / str(step)).is_dir():  # latest commits it: then the kill
            time.sleep(0.01)
        os.kill(os.getpid(), signal.SIGKILL)
    return real_save(manager, step, *args, **kwargs)
ocp.CheckpointManager.save = save
training.train_and_evaluate(tiny_config(cache_dir), workdir)
"""


def test_a_sigkill_in_the_save_gap_of_the_best_step_resumes_to_the_uninterrupted_results(tiny_run, cache_dir, tmp_path):
    """SIGKILL once latest holds the uninterrupted run's best step and before best does: the resumed run has nothing
    left to train, yet its best checkpoint, train_results.json and parameters are the uninterrupted run's."""
    best = tiny_run[1]["best_step"]
    command = [sys.executable, "-c", KILL_IN_THE_SAVE_GAP, str(tmp_path), str(cache_dir), str(best)]
    env = {**ENV, "PYTHONPATH": str(ROOT / "tests")}
    killed = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert killed.returncode == -signal.SIGKILL, killed.stderr[-2000:]
    assert str(best) in step_dirs(tmp_path / "checkpoints" / "latest")
    assert str(best) not in step_dirs(tmp_path / "checkpoints" / "best")
    training.train_and_evaluate(tiny_config(cache_dir), tmp_path)
    assert results(tmp_path)["best_step"] == best
    assert_resumed_as_uninterrupted(tmp_path, tiny_run)


def damage(step: Path, how: str) -> None:
    if how == "zeroed data files":
        for file in (step / "default").rglob("d/*"):
            file.write_bytes(bytes(file.stat().st_size))
    else:  # Orbax: "Unable to retrieve default item"
        shutil.rmtree(step / "default")


@pytest.mark.parametrize("how", ["zeroed data files", "deleted default item"])
def test_a_damaged_newest_checkpoint_is_set_aside_and_the_run_resumes_from_the_one_before(
    tiny_run, cache_dir, tmp_path, how
):
    workdir, spe = tmp_path / "run", tiny_run[1]["steps_per_epoch"]
    last, before = 4 * spe, 3 * spe
    shutil.copytree(tiny_run[0], workdir)
    (workdir / "train_results.json").unlink()
    damage(workdir / "checkpoints" / "latest" / str(last), how)
    aside = workdir / "checkpoints" / "unreadable" / f"latest-{last}"
    with pytest.warns(UserWarning, match=rf"step {last} .* does not restore .*; moved it to {aside} and resumed from "
                      rf"step {before}"):  # fmt: skip
        training.train_and_evaluate(tiny_config(cache_dir), workdir)
    assert (aside / "_CHECKPOINT_METADATA").is_file()  # kept for inspection
    assert_resumed_as_uninterrupted(workdir, tiny_run)


def test_a_damaged_step_asked_for_by_number_raises_and_latest_falls_back(tiny_run, tmp_path):
    shutil.copytree(tiny_run[0] / "checkpoints", tmp_path / "checkpoints")
    spe = tiny_run[1]["steps_per_epoch"]
    last = 4 * spe
    damage(tmp_path / "checkpoints" / "latest" / str(last), "zeroed data files")
    checkpoints = Checkpoints(tmp_path / "checkpoints")
    try:
        with pytest.raises(UnreadableCheckpoint, match=rf"the checkpoint at step {last} in .* does not restore \("):
            checkpoints.read(last)
        with pytest.warns(UserWarning, match=rf"step {last} .* does not restore .*; using step {last - spe}"):
            assert int(checkpoints.read("latest")["step"]) == last - spe
    finally:
        checkpoints.close()
    assert str(last) in step_dirs(tmp_path / "checkpoints" / "latest")  # a reader moves nothing


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"train.batch_size": 0}, r"config.train.batch_size must be a positive multiple of the device count \(2\)"),
        ({"train.batch_size": 3}, r"config.train.batch_size must be a positive multiple of the device count \(2\)"),
        ({"train.num_epochs": 0}, r"config.train.num_epochs must be >= 1, got 0"),
        ({"train.eval_every": 0}, r"config.train.eval_every must be >= 1, got 0"),
        ({"train.num_seeds": 0}, r"config.train.num_seeds must be >= 1, got 0"),
        ({"train.seed_chunk": -1}, r"config.train.seed_chunk must be >= 0 \(0: all seeds vmapped at once\), got -1"),
        ({"train.keep_checkpoints": 0}, r"config.train.keep_checkpoints must be >= 1, got 0"),
        ({"train.log_every": -1}, r"config.train.log_every must be >= 1, got -1"),
        ({"train.eval_batch_size": 0}, r"config.train.eval_batch_size must be >= 1, got 0"),
        ({"data.val_fraction": 0.0}, r"the validation set has no planning windows: config.data.val_fraction=0.0"),
        ({"data.world.videos_per_task": 4}, r"the validation set has no planning windows: config.data.val_fraction"),
        ({"data.test_fraction": 0.0}, r"the test set has no planning windows: config.data.test_fraction=0.0"),
        ({"data.split": "file"}, r"the test set has no planning windows: config.data.test_file='.*unknown.json'"),
        ({"train.select_on": "loss"}, r"config.train.select_on must be one of \('sr', .*\), got 'loss'"),
        ({"train.select_on": "open_loop_success"}, r"select_on='open_loop_success' needs .*\.source 'ur5' \(got"),
    ],
)
def test_a_config_a_run_cannot_finish_is_refused_before_training(cache_dir, tmp_path, overrides, message):
    unknown = tmp_path / "unknown.json"  # the test file of split "file": no video of the world
    unknown.write_text(json.dumps([{"vid": "no-such-video", "task": "0"}]))
    with pytest.raises(ValueError, match=message):
        training.train_and_evaluate(
            tiny_config(cache_dir, **overrides, **{"data.test_file": str(unknown)}), tmp_path / "run"
        )
    assert not (tmp_path / "run" / "config.json").exists() and not (tmp_path / "run" / "checkpoints").exists()


@pytest.mark.parametrize("script", ["train.py", "evaluate.py"])
def test_an_unknown_config_field_on_the_command_line_is_a_one_line_error(script, tmp_path):
    command = [sys.executable, script, "--config", "configs/synthetic_t3.py:plain", "--workdir", str(tmp_path)]
    failed = subprocess.run([*command, "--config.model.nope=1"], cwd=ROOT, env=ENV, capture_output=True, text=True)
    assert failed.returncode == 1 and "Traceback" not in failed.stderr, failed.stderr[-2000:]
    assert failed.stderr.splitlines()[-1].startswith(
        "error: --config.model.nope: config.model has no field 'nope' (its fields: ddn, encoder, kind, plate"
    )


HOLD_THE_LOCK = """
import sys, time
from pathlib import Path
from plate_jax.workdir import workdir_lock
with workdir_lock(Path(sys.argv[1])):
    print("locked", flush=True)
    time.sleep(300)
"""


def test_a_second_training_on_a_workdir_fails_at_once_naming_the_holder(cache_dir, tmp_path):
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD_THE_LOCK, str(tmp_path)], cwd=ROOT, env=ENV, stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline() == "locked\n"
        with pytest.raises(WorkdirBusy, match=rf"in use by another training run \(pid {holder.pid} on host "
                           rf"{socket.gethostname()}, started 20"):  # fmt: skip
            training.train_and_evaluate(tiny_config(cache_dir), tmp_path)
        assert not (tmp_path / "config.json").exists()
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    assert (tmp_path / ".lock").read_text().startswith(f"pid {holder.pid} ")  # a killed holder's file: no lock
    with pytest.raises(ValueError, match="num_epochs"):  # the lock is taken, and released on the exception
        training.train_and_evaluate(tiny_config(cache_dir, **{"train.num_epochs": 0}), tmp_path)
    with workdir_lock(tmp_path):
        assert (tmp_path / ".lock").read_text().startswith(f"pid {os.getpid()} ")


def test_a_diverging_run_names_the_videos_of_the_batch_and_says_no_checkpoint_exists(cache_dir, tmp_path):
    """Features of one training video scaled to 1e30: the loss overflows in the first batch holding one of its
    windows, in epoch 1, before any checkpoint."""
    config = tiny_config(cache_dir)
    data = load_datasets(config.data)
    video = data.train.video[0]
    obs = data.train.obs.copy()
    obs[data.train.video == video] *= 1e30
    data = dataclasses.replace(data, train=dataclasses.replace(data.train, obs=obs))
    first = next(i for i, b in enumerate(batches(data.train, 8, seed=0, epoch=0)) if video in b["video"])
    in_batch = next(b for i, b in enumerate(batches(data.train, 8, seed=0, epoch=0)) if i == first)["video"]
    names = ", ".join(sorted({data.train.video_names[v] for v in in_batch}))
    with pytest.raises(training.TrainingDiverged) as diverged:
        training.train_and_evaluate(config, tmp_path, data)
    assert str(diverged.value) == (
        f"the training loss became non-finite in epoch 1 at step {first + 1}, in a batch of the videos {names}; "
        f"no checkpoint exists yet in {tmp_path / 'checkpoints'}"
    )
    assert data.train.video_names[video] in names


def test_best_keeps_the_highest_validation_score_and_reads_workdirs_that_recorded_val_sr(tiny_run, tmp_path):
    checkpoints = Checkpoints(tiny_run[0] / "checkpoints", reader=True)
    state = checkpoints.read("latest")
    checkpoints.close()
    checkpoints = Checkpoints(tmp_path / "new")
    for step, score in ((1, 0.2), (2, 0.7), (3, 0.4), (4, None)):
        checkpoints.save(step, state, score)
    checkpoints.close()
    options = ocp.CheckpointManagerOptions(max_to_keep=1, best_fn=lambda m: m["val_sr"], best_mode="max")
    old = ocp.CheckpointManager(
        tmp_path / "old" / "best", item_handlers=ocp.StandardCheckpointHandler(), options=options
    )
    old.save(5, args=ocp.args.StandardSave(state), metrics={"val_sr": 0.3})  # as runs before train.select_on saved
    old.wait_until_finished()
    old.close()
    for directory, best in (("new", 2), ("old", 5)):
        checkpoints = Checkpoints(tmp_path / directory, reader=True)
        assert checkpoints.best_step() == best
        checkpoints.close()
