"""Training: train_and_evaluate(config, workdir), the loop around the steps of plate_jax.steps, and validation.

train.num_seeds = S trains S independent seeds in one jitted step (steps.seeds_step): seed s is the run that
config.seed + s would give alone, its initialisation, dropout keys and data order. Data order is a function of
(seed, epoch) and dropout keys of (seed, step), so a run resumed from a checkpoint at an epoch boundary ends with
exactly the parameters of an uninterrupted run; a run killed at any moment, or whose newest checkpoint is damaged,
resumes (plate_jax.checkpointing) to the train_results.json of an uninterrupted one. A run holds WORKDIR/.lock, so a
second one on the workdir fails at once, and a config it could not finish is refused before any training.
"""

from __future__ import annotations

import functools
import json
import time
from collections.abc import Iterator
from pathlib import Path

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np
from tensorboardX import SummaryWriter
from tqdm import tqdm

from plate_jax import distributed, metrics, planner, planning
from plate_jax.checkpointing import Checkpoints
from plate_jax.data import Datasets, load_datasets
from plate_jax.data.pipeline import Batch, PlanningSet, batches
from plate_jax.envs import closed_loop, reacher
from plate_jax.models import make_model
from plate_jax.reports.tables import training_table
from plate_jax.steps import TrainState, create_train_states, eval_step, first_step, seed_keys, seeds_step, unstack
from plate_jax.workdir import record_config, record_split, workdir_lock


class TrainingDiverged(RuntimeError):
    """The loss became non-finite; the checkpoints from before it are kept."""


def normalise(sums: dict, horizon: int) -> dict[str, float]:
    """Per-sample means of summed metrics (over every seed, when they have a seed axis); correct actions become the
    teacher-forced step accuracy."""
    sums = {key: float(np.sum(value)) for key, value in jax.device_get(sums).items()}
    count = sums.pop("count")
    out = {key: value / count for key, value in sums.items()}
    out["teacher_forced_accuracy"] = out.pop("correct_actions") / horizon
    return out


def _add(total: dict | None, sums: dict) -> dict:
    return sums if total is None else jax.tree.map(jnp.add, total, sums)


def validate_seeds(states: TrainState, model, windows: PlanningSet, batch_size: int, reaching=None) -> dict:
    """validate for each seed of states [S, ...] (host arrays): the seeds' mean of every metric and, with more than
    one seed, each seed's under "seeds"."""
    per_seed = [validate(state, model, windows, batch_size, reaching) for state in unstack(states)]
    result = {key: float(np.mean([r[key] for r in per_seed])) for key in per_seed[0]}
    if len(per_seed) > 1:
        result["seeds"] = per_seed
    return result


def validate(state: TrainState, model, windows: PlanningSet, batch_size: int, reaching=None) -> dict[str, float]:
    """Teacher-forced loss terms and greedy-planning SR / accuracy / per-sample mIoU on a planning set; with
    `reaching` (reaching_validation), also the greedy plans' open-loop success on the validation episodes."""
    total = None
    for batch in batches(windows, batch_size, seed=0, epoch=0, shuffle=False, drop_remainder=False):
        total = _add(total, eval_step(state, batch))
    result = normalise(total, windows.horizon)
    greedy = planning.plan_set(model, {"params": state.planning_params}, windows, batch_size=batch_size)
    result.update(metrics.compute(greedy, windows.actions))
    if reaching is not None:
        result["open_loop_success"] = reaching(model, {"params": state.planning_params})
    return result


def reaching_validation(config: ml_collections.ConfigDict, data: Datasets):
    """ur5: (model, variables) -> the greedy plans' open-loop success on data.val_episodes, with fixed images and
    execution noise; None for the feature worlds."""
    if data.val_episodes is None:
        return None
    env, (episodes, appearances) = reacher.ReacherConfig(**config.data.reacher), data.val_episodes
    return functools.partial(
        closed_loop.greedy_success, env, episodes=episodes, appearances=appearances, key=reaching_key(config),
        horizon=config.data.horizon, size=config.data.ur5.image_size,
    )  # fmt: skip


def reaching_key(config: ml_collections.ConfigDict) -> jax.Array:
    """The key of the validation episodes' images and execution noise in closed loop (reaching_validation's)."""
    return jax.random.fold_in(jax.random.key(config.seed), 8)


class _Log:
    """metrics.jsonl (deterministic content: no wall-clock times) and TensorBoard scalars; written by process 0."""

    def __init__(self, workdir: Path, resume_step: int):
        self.enabled = jax.process_index() == 0
        self.path = workdir / "metrics.jsonl"
        if not self.enabled:
            return
        kept = []
        if self.path.exists():  # drop what a killed run logged after its last checkpoint
            kept = [line for line in self.path.read_text().splitlines() if json.loads(line)["step"] <= resume_step]
        self.path.write_text("".join(line + "\n" for line in kept))
        self.writer = SummaryWriter(str(workdir / "tensorboard"))

    def write(self, step: int, split: str, values: dict[str, float]) -> None:
        if not self.enabled:
            return
        with self.path.open("a") as f:
            f.write(json.dumps({"step": step, "split": split, **values}) + "\n")
        for key, value in values.items():
            if key == "seeds":  # each seed's metrics, under split/seed_s/
                for s, seed in enumerate(value):
                    for name, number in seed.items():
                        self.writer.add_scalar(f"{split}/seed_{s}/{name}", number, step)
            else:
                self.writer.add_scalar(f"{split}/{key}", value, step)

    def close(self) -> None:
        if self.enabled:
            self.writer.close()


def seed_batches(config: ml_collections.ConfigDict, train: PlanningSet, epoch: int) -> Iterator[Batch]:
    """This process's rows of each global batch of one epoch, for every seed in its own order: arrays [S, B, ...]
    ([B, ...] for one seed)."""
    per_seed = [
        batches(
            train,
            config.train.batch_size,
            seed=config.seed + s,
            epoch=epoch,
            process_index=jax.process_index(),
            process_count=jax.process_count(),
        )
        for s in range(config.train.num_seeds)
    ]
    if len(per_seed) == 1:
        yield from per_seed[0]
        return
    for seeds in zip(*per_seed, strict=True):
        yield {key: np.stack([batch[key] for batch in seeds]) for key in seeds[0]}


# config.train fields that must be at least 1 (batch_size: a positive multiple of the device count).
AT_LEAST_ONE = ("num_epochs", "num_seeds", "eval_every", "log_every", "keep_checkpoints", "eval_batch_size")
# Validation metrics config.train.select_on may pick the best checkpoint by (open_loop_success: ur5 only).
SELECTABLE = ("sr", "accuracy", "miou", "open_loop_success")


def check_train(train: ml_collections.ConfigDict, num_devices: int) -> None:
    """Refuse config.train fields a run could not finish with, before any data is loaded."""
    if train.batch_size < 1 or train.batch_size % num_devices:
        raise ValueError(
            f"config.train.batch_size must be a positive multiple of the device count ({num_devices}), "
            f"got {train.batch_size}"
        )
    for name in AT_LEAST_ONE:
        if train[name] < 1:
            raise ValueError(f"config.train.{name} must be >= 1, got {train[name]}")
    if train.seed_chunk < 0:
        raise ValueError(f"config.train.seed_chunk must be >= 0 (0: all seeds vmapped at once), got {train.seed_chunk}")
    if not 0 <= train.ema_decay < 1:
        raise ValueError(f"config.train.ema_decay must lie in [0, 1) (0: off), got {train.ema_decay}")
    if train.select_on not in SELECTABLE:
        raise ValueError(f"config.train.select_on must be one of {SELECTABLE}, got {train.select_on!r}")


def check_splits(data: Datasets, config: ml_collections.ConfigDict) -> None:
    """Refuse a training set smaller than one batch and an empty validation or test set (naming the config.data
    fields that decide it), before any training."""
    if len(data.train) < config.train.batch_size:
        raise ValueError(f"train.batch_size={config.train.batch_size} exceeds the {len(data.train)} training windows")
    d = config.data
    if d.source == "ur5":
        causes = {
            "val": f"config.data.ur5.num_val_demos={d.ur5.num_val_demos}; raise it",
            "test": f"config.data.ur5.num_test_episodes={d.ur5.num_test_episodes}; raise it",
        }
    else:
        causes = {
            "val": f"config.data.val_fraction={d.val_fraction} holds out round(val_fraction * n) of each task's n "
            "training videos, none here; raise it",
            "test": {
                "random": f"config.data.test_fraction={d.test_fraction} puts round(test_fraction * n) of each task's "
                "n videos in test, none here; raise it",
                "official": "the release's videos_val.csv (config.data.split='official') names no loaded video",
                "file": f"config.data.test_file={d.test_file!r} names no loaded video; check it",
            }.get(d.split, f"config.data.split={d.split!r}"),
        }
    if config.train.select_on == "open_loop_success" and data.val_episodes is None:
        raise ValueError(
            "config.train.select_on='open_loop_success' needs closed-loop validation episodes: config.data.source "
            f"'ur5' (got {d.source!r}) with config.data.ur5.num_val_episodes >= 1"
        )
    for name, label in (("val", "validation"), ("test", "test")):
        if not len(getattr(data, name)):
            raise ValueError(
                f"the {label} set has no planning windows: {causes[name]} (or, if its videos are too short for "
                f"config.data.horizon={d.horizon}, lower that); nothing was trained"
            )


def divergence(config, train: PlanningSet, epoch: int, losses: list, last: int | None, directory: Path) -> str:
    """TrainingDiverged's message: the first step of the epoch whose loss (of any seed) was non-finite, the videos
    of its batch, and the last checkpoint (or that none exists). losses: each step's loss sum, [S] or scalar."""
    finite_NxS = np.isfinite(np.stack([np.asarray(loss) for loss in losses]).reshape(len(losses), -1))
    i, s = (int(x) for x in np.argwhere(~finite_NxS)[0])
    order = batches(train, config.train.batch_size, seed=config.seed + s, epoch=epoch)  # its global batches
    batch = next(batch for j, batch in enumerate(order) if j == i)
    videos = ", ".join(sorted({train.video_names[v] for v in batch["video"]}))
    seed = f" of seed {s}" if config.train.num_seeds > 1 else ""
    saved = f"the last good checkpoint is step {last} in" if last is not None else "no checkpoint exists yet in"
    return (
        f"the training loss{seed} became non-finite in epoch {epoch + 1} at step {epoch * len(losses) + i + 1}, "
        f"in a batch of the videos {videos}; {saved} {directory}"
    )


def _exclusive(train):
    """`train` with its workdir created and held (workdir_lock) for the whole run, an exception's end included."""

    @functools.wraps(train)
    def locked(config: ml_collections.ConfigDict, workdir: str | Path, data: Datasets | None = None) -> dict:
        Path(workdir).mkdir(parents=True, exist_ok=True)
        with workdir_lock(Path(workdir)):
            return train(config, workdir, data)

    return locked


@_exclusive
def train_and_evaluate(config: ml_collections.ConfigDict, workdir: str | Path, data: Datasets | None = None) -> dict:
    """Train, validate every eval_every epochs, keep checkpoints, write train_results.json for the best checkpoint.

    `data`: the datasets config.data describes, when the caller has loaded them already (else loaded here).
    Data-parallel over all devices of all processes (plate_jax.distributed); process 0 writes logs and results.
    The workdir is locked for the run (workdir_lock); a config it could not finish is refused before any training.
    """
    workdir = Path(workdir)
    primary = jax.process_index() == 0
    mesh = distributed.data_mesh(config.train.num_devices)
    check_train(config.train, mesh.size)
    load_start = time.perf_counter()
    if data is None:
        data = load_datasets(config.data)
        if primary:
            print(data.report)
    load_seconds = time.perf_counter() - load_start
    check_splits(data, config)
    record_config(config, workdir)
    planner.record(config, workdir, data)  # what plate_jax.load_planner needs
    record_split(data, workdir)

    model = make_model(config, data.train.num_actions)
    _, dropout_keys = seed_keys(config)
    steps_per_epoch = len(data.train) // config.train.batch_size
    total_steps = steps_per_epoch * config.train.num_epochs
    state = create_train_states(
        config, model, data.train.obs_shape, data.train.obs.dtype, total_steps, train_obs=data.train.obs
    )
    state = distributed.replicate(mesh, state)
    checkpoints = Checkpoints(workdir / "checkpoints", keep=config.train.keep_checkpoints)
    state = checkpoints.resume(state)
    if primary and checkpoints.latest_step() is not None:
        print(f"resumed from step {first_step(state)} in {workdir / 'checkpoints'}")
    start_epoch = first_step(state) // steps_per_epoch
    log = _Log(workdir, first_step(state))
    # One global-batch step for every seed: the dropout key depends on the seed and the step only, so no result
    # depends on the device count.
    step_fn = jax.jit(functools.partial(seeds_step, chunk=config.train.seed_chunk), donate_argnums=0)

    reaching = reaching_validation(config, data)
    horizon, start_time, trained = config.data.horizon, time.perf_counter(), 0
    progress = tqdm(total=total_steps, initial=int(start_epoch * steps_per_epoch), disable=not primary)
    try:
        for epoch in range(start_epoch, config.train.num_epochs):
            epoch_sums, window, losses = None, None, []
            for i, batch in enumerate(seed_batches(config, data.train, epoch)):
                batch = distributed.global_batch(mesh, batch, seed_axis=config.train.num_seeds > 1)
                state, sums = step_fn(state, batch, dropout_keys)
                epoch_sums, window = _add(epoch_sums, sums), _add(window, sums)
                losses.append(sums["loss"])
                step = epoch * steps_per_epoch + i + 1
                progress.update()
                trained += config.train.batch_size
                if step % config.train.log_every == 0:
                    values = normalise(window, horizon)
                    log.write(step, "train", values)
                    progress.set_postfix(loss=f"{values['loss']:.3f}")
                    window = None
            step = (epoch + 1) * steps_per_epoch
            if not np.isfinite(np.asarray(epoch_sums["loss"])).all():
                last = checkpoints.latest_step()  # None before the first save
                raise TrainingDiverged(divergence(config, data.train, epoch, losses, last, workdir / "checkpoints"))
            val = None
            if (epoch + 1) % config.train.eval_every == 0 or epoch + 1 == config.train.num_epochs:
                val = validate_seeds(
                    distributed.to_host(state), model, data.val, config.train.eval_batch_size, reaching
                )
                log.write(step, "val", val)
            checkpoints.save(step, state, None if val is None else val[config.train.select_on])
    finally:
        progress.close()
        checkpoints.close()
        log.close()
    seconds = time.perf_counter() - start_time

    checkpoints = Checkpoints(workdir / "checkpoints", keep=config.train.keep_checkpoints)
    best = distributed.to_host(checkpoints.restore("best", state))
    results = {
        "best_step": checkpoints.best_step(),
        "selected_on": config.train.select_on,
        "val": validate_seeds(best, model, data.val, config.train.eval_batch_size, reaching),
        "test": validate_seeds(best, model, data.test, config.train.eval_batch_size),
        "num_train_windows": len(data.train),
        "steps_per_epoch": steps_per_epoch,
        "load_seconds": load_seconds,
        "train_seconds": seconds,
        "train_samples_per_second": trained / seconds if trained else None,
    }
    checkpoints.close()
    if primary:
        (workdir / "train_results.json").write_text(json.dumps(results, indent=2) + "\n")
        print(training_table(results, horizon))
    return results
