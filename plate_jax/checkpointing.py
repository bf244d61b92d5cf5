"""Checkpoints: the only module that touches Orbax.

WORKDIR/checkpoints/latest keeps the newest `keep` train states, WORKDIR/checkpoints/best the one with the highest
validation score (the metric config.train.select_on names). Orbax writes each checkpoint to a temporary folder and
renames it when complete, so a process killed mid-save leaves the previous checkpoints intact and the partial one is
ignored. A validated latest checkpoint records its validation score too, and resume() offers best the steps a kill
between the two saves kept from it; newer latest checkpoints that do not restore are moved to checkpoints/unreadable/
(with a warning) and the run resumes from the newest that does. So a run killed at any moment, or with a damaged
newest checkpoint, ends as an uninterrupted one.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import jax
import orbax.checkpoint as ocp
from flax import serialization
from jax.experimental import multihost_utils


class UnreadableCheckpoint(ValueError):
    """A checkpoint whose files do not restore (damaged, truncated or partly deleted)."""


class Checkpoints:
    def __init__(self, directory: str | Path, *, keep: int = 3, reader: bool = False):
        """reader: for a reader beside a training that may still run (evaluation, load_planner), which must leave the
        temporary folders of saves in progress alone."""
        self.directory = Path(directory).absolute()
        self.latest = ocp.CheckpointManager(
            self.directory / "latest",
            item_handlers=ocp.StandardCheckpointHandler(),  # also lets a fresh process read the saved shapes
            options=ocp.CheckpointManagerOptions(
                max_to_keep=keep,
                cleanup_tmp_directories=not reader,
                multiprocessing_options=_barriers("latest"),
            ),
        )
        self.best = ocp.CheckpointManager(
            self.directory / "best",
            item_handlers=ocp.StandardCheckpointHandler(),
            options=ocp.CheckpointManagerOptions(
                max_to_keep=1,
                best_fn=_score,
                best_mode="max",
                cleanup_tmp_directories=not reader,
                multiprocessing_options=_barriers("best"),
            ),
        )

    def save(self, step: int, state, val_score: float | None = None) -> None:
        """Save to latest; with a validation score also offer it to best (kept if its score is the highest). Latest
        records the score as well, for resume() to offer the step again if the process dies before best has it."""
        metrics = None if val_score is None else {"val_score": float(val_score)}
        self.latest.save(step, args=ocp.args.StandardSave(state), custom_metadata=metrics)
        if metrics is not None:  # a step best holds already (saved before a kill) is skipped by Orbax
            self.best.save(step, args=ocp.args.StandardSave(state), metrics=metrics)

    def latest_step(self) -> int | None:
        return self.latest.latest_step()

    def best_step(self) -> int | None:
        return self.best.best_step()

    def resume(self, target):
        """The newest latest state that restores, into the structure and shardings of `target` (`target` itself when
        latest is empty). Newer steps that do not restore are moved to checkpoints/unreadable/, with a warning, so the
        run saves them again; validated steps newer than best's (a kill came between the two saves) are offered to
        best now, so best holds what an uninterrupted run's would."""
        if self.latest_step() is None:
            return target
        step, state, skipped = self._newest_restorable(target)
        for bad, error in skipped:
            aside = self._set_aside(bad)
            warnings.warn(f"{error}; moved it to {aside} and resumed from step {step}", stacklevel=2)
        if skipped:
            if jax.process_count() > 1:
                multihost_utils.sync_global_devices("plate_jax: unreadable checkpoints set aside")
            self.latest.reload()
        for kept in self.latest.all_steps():
            recorded = self.latest.metadata(kept).custom_metadata
            if recorded and kept > max(self.best.all_steps(), default=-1):
                kept_state = state if kept == step else self._load(self.latest, kept, target)
                self.best.save(kept, args=ocp.args.StandardSave(kept_state), metrics={"val_score": _score(recorded)})
        return state

    def restore(self, which: str | int, target):
        """Restore into the structure and shardings of `target` (a state or its jax.ShapeDtypeStruct tree):
        'latest', 'best', or a step kept in either. Any device count or process count may have saved it. 'latest' is
        the newest step that restores (a warning names each newer one skipped); 'best' or a step that does not
        restore raises UnreadableCheckpoint."""
        return self._get(which, target)

    def read(self, which: str | int = "latest") -> dict:
        """The saved state as a plain dict of arrays on this process's first device, without a target."""
        return self._get(which, None)

    def _get(self, which: str | int, target):
        if which == "latest":
            step, state, skipped = self._newest_restorable(target)
            for _, error in skipped:
                warnings.warn(f"{error}; using step {step}", stacklevel=3)
            return state
        return self._load(*self._find(which), target)

    def _newest_restorable(self, target) -> tuple[int, object, list[tuple[int, UnreadableCheckpoint]]]:
        """The newest latest step that restores, its state, and each newer step with its error."""
        skipped = []
        for step in sorted(self.latest.all_steps(), reverse=True):
            try:
                return step, self._load(self.latest, step, target), skipped
            except UnreadableCheckpoint as error:
                skipped.append((step, error))
        if skipped:
            raise UnreadableCheckpoint(
                f"no checkpoint in {self.latest.directory} restores: " + "; ".join(str(e) for _, e in skipped)
            )
        raise self._missing("latest")

    def _load(self, manager: ocp.CheckpointManager, step: int, target):
        """Step `step` of `manager` in the structure and shardings of `target`, or (None) as saved, on this process's
        first device. UnreadableCheckpoint when its files do not restore."""
        try:
            saved = manager.item_metadata(step).tree
        except Exception as error:
            raise _unreadable(manager, step, error) from error
        if target is None:
            device = jax.sharding.make_single_device_sharding(jax.local_devices()[0])
            abstract = jax.tree.map(lambda leaf: jax.ShapeDtypeStruct(leaf.shape, leaf.dtype, sharding=device), saved)
        else:
            differences = _shape_differences(saved, serialization.to_state_dict(target))
            if differences:
                raise ValueError(
                    f"the checkpoint at step {step} in {manager.directory} does not fit this model: "
                    + "; ".join(differences)
                )
            abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, target)
        try:
            return manager.restore(step, args=ocp.args.StandardRestore(abstract))
        except Exception as error:
            raise _unreadable(manager, step, error) from error

    def _set_aside(self, step: int) -> Path:
        """Move latest's `step` to checkpoints/unreadable/latest-STEP[.N] (process 0), where it stays for inspection."""
        aside, n = self.directory / "unreadable" / f"latest-{step}", 0
        while aside.exists():  # set aside before, in an earlier run
            n += 1
            aside = aside.with_name(f"latest-{step}.{n}")
        if jax.process_index() == 0:
            aside.parent.mkdir(exist_ok=True)
            (self.latest.directory / str(step)).rename(aside)
        return aside

    def _find(self, which: str | int) -> tuple[ocp.CheckpointManager, int]:
        if isinstance(which, int):
            manager = self.latest if which in self.latest.all_steps() else self.best
            step = which if which in manager.all_steps() else None
        else:
            manager = {"latest": self.latest, "best": self.best}[which]
            step = manager.latest_step() if which == "latest" else manager.best_step()
        if step is None:
            raise self._missing(which)
        return manager, step

    def _missing(self, which: str | int) -> FileNotFoundError:
        kept = sorted({*self.latest.all_steps(), *self.best.all_steps()})
        return FileNotFoundError(f"no {which} checkpoint in {self.directory} (steps kept: {kept})")

    def close(self) -> None:
        """Wait for pending saves and release the managers."""
        for manager in (self.latest, self.best):
            manager.wait_until_finished()
            manager.close()


def _score(metrics: dict) -> float:
    """The validation score a checkpoint was saved with (workdirs written before train.select_on: its SR, "val_sr")."""
    return metrics["val_score"] if "val_score" in metrics else metrics["val_sr"]


def _barriers(name: str) -> ocp.options.MultiprocessingOptions:
    """Both managers save the same step; across processes their barriers need distinct names, or they collide."""
    return ocp.options.MultiprocessingOptions(barrier_sync_key_prefix=name)


def _unreadable(manager: ocp.CheckpointManager, step: int, error: Exception) -> UnreadableCheckpoint:
    """The error of a step whose files do not restore, with Orbax's or TensorStore's cause in one short line."""
    cause = " ".join(str(error).split(" [tensorstore_spec=")[0].split())
    cause = cause if len(cause) <= 300 else cause[:300] + "..."
    return UnreadableCheckpoint(
        f"the checkpoint at step {step} in {manager.directory} does not restore ({type(error).__name__}: {cause})"
    )


def _shape_differences(saved: dict, expected: dict, limit: int = 5) -> list[str]:
    """Leaves missing on either side or of another shape, named by their path: the first `limit` of them."""

    def shapes(tree) -> dict[str, tuple]:
        leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
        name = lambda key: str(getattr(key, "key", getattr(key, "idx", getattr(key, "name", key))))  # noqa: E731
        return {"/".join(map(name, path)): tuple(getattr(x, "shape", ())) for path, x in leaves}

    saved, expected = shapes(saved), shapes(expected)
    expected = dict(sorted(expected.items(), key=lambda item: not item[0].startswith("params")))  # parameters first
    differences = [f"{name}: checkpoint {saved[name]}, model {shape}" for name, shape in expected.items()
                   if name in saved and saved[name] != shape]  # fmt: skip
    differences += [f"{name}: not in the checkpoint" for name in expected if name not in saved]
    differences += [f"{name}: not in the model" for name in saved if name not in expected]
    return differences[:limit]
