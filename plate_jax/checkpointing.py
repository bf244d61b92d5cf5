"""Checkpoints: the only module that touches Orbax.

WORKDIR/checkpoints/latest keeps the newest `keep` train states, WORKDIR/checkpoints/best the one with the highest
validation SR. Orbax writes each checkpoint to a temporary folder and renames it when complete, so a process killed
mid-save leaves the previous checkpoints intact and the partial one is ignored.
"""

from __future__ import annotations

from pathlib import Path

import jax
import orbax.checkpoint as ocp
from flax import serialization


class Checkpoints:
    def __init__(self, directory: str | Path, *, keep: int = 3):
        directory = Path(directory).absolute()
        self.latest = ocp.CheckpointManager(
            directory / "latest",
            item_handlers=ocp.StandardCheckpointHandler(),  # also lets a fresh process read the saved shapes
            options=ocp.CheckpointManagerOptions(
                max_to_keep=keep, cleanup_tmp_directories=True, multiprocessing_options=_barriers("latest")
            ),
        )
        self.best = ocp.CheckpointManager(
            directory / "best",
            item_handlers=ocp.StandardCheckpointHandler(),
            options=ocp.CheckpointManagerOptions(
                max_to_keep=1,
                best_fn=lambda m: m["val_sr"],
                best_mode="max",
                cleanup_tmp_directories=True,
                multiprocessing_options=_barriers("best"),
            ),
        )

    def save(self, step: int, state, val_metrics: dict[str, float] | None = None) -> None:
        """Save to latest; with validation metrics also offer it to best (kept if its val_sr is the highest)."""
        self.latest.save(step, args=ocp.args.StandardSave(state))
        if val_metrics is not None:
            self.best.save(step, args=ocp.args.StandardSave(state), metrics={"val_sr": float(val_metrics["sr"])})

    def latest_step(self) -> int | None:
        return self.latest.latest_step()

    def best_step(self) -> int | None:
        return self.best.best_step()

    def restore(self, which: str | int, target):
        """Restore into the structure and shardings of `target` (a state or its jax.ShapeDtypeStruct tree):
        'latest', 'best', or a step kept in either. Any device count or process count may have saved it."""
        manager, step = self._find(which)
        differences = _shape_differences(manager.item_metadata(step).tree, serialization.to_state_dict(target))
        if differences:
            raise ValueError(
                f"the checkpoint at step {step} in {manager.directory} does not fit this model: "
                + "; ".join(differences)
            )
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, target)
        return manager.restore(step, args=ocp.args.StandardRestore(abstract))

    def read(self, which: str | int = "latest") -> dict:
        """The saved state as a plain dict of arrays on this process's first device, without a target."""
        manager, step = self._find(which)
        device = jax.sharding.make_single_device_sharding(jax.local_devices()[0])
        abstract = jax.tree.map(
            lambda leaf: jax.ShapeDtypeStruct(leaf.shape, leaf.dtype, sharding=device), manager.item_metadata(step).tree
        )
        return manager.restore(step, args=ocp.args.StandardRestore(abstract))

    def _find(self, which: str | int) -> tuple[ocp.CheckpointManager, int]:
        if isinstance(which, int):
            manager = self.latest if which in self.latest.all_steps() else self.best
            step = which if which in manager.all_steps() else None
        else:
            manager = {"latest": self.latest, "best": self.best}[which]
            step = manager.latest_step() if which == "latest" else manager.best_step()
        if step is None:
            kept = sorted({*self.latest.all_steps(), *self.best.all_steps()})
            raise FileNotFoundError(f"no {which} checkpoint in {manager.directory.parent} (steps kept: {kept})")
        return manager, step

    def close(self) -> None:
        """Wait for pending saves and release the managers."""
        for manager in (self.latest, self.best):
            manager.wait_until_finished()
            manager.close()


def _barriers(name: str) -> ocp.options.MultiprocessingOptions:
    """Both managers save the same step; across processes their barriers need distinct names, or they collide."""
    return ocp.options.MultiprocessingOptions(barrier_sync_key_prefix=name)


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
