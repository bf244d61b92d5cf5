"""Checkpoints: the only module that touches Orbax.

WORKDIR/checkpoints/latest keeps the newest `keep` train states, WORKDIR/checkpoints/best the one with the highest
validation SR. Orbax writes each checkpoint to a temporary folder and renames it when complete, so a process killed
mid-save leaves the previous checkpoints intact and the partial one is ignored.
"""

from __future__ import annotations

from pathlib import Path

import jax
import orbax.checkpoint as ocp


class Checkpoints:
    def __init__(self, directory: str | Path, *, keep: int = 3):
        directory = Path(directory).absolute()
        self.latest = ocp.CheckpointManager(
            directory / "latest", options=ocp.CheckpointManagerOptions(max_to_keep=keep, cleanup_tmp_directories=True)
        )
        self.best = ocp.CheckpointManager(
            directory / "best",
            options=ocp.CheckpointManagerOptions(
                max_to_keep=1, best_fn=lambda m: m["val_sr"], best_mode="max", cleanup_tmp_directories=True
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
        """Restore into the structure of `target` (a state or its jax.ShapeDtypeStruct tree): 'latest', 'best', or
        a step kept in either."""
        if isinstance(which, int):
            manager = self.latest if which in self.latest.all_steps() else self.best
            step = which if which in manager.all_steps() else None
        else:
            manager = {"latest": self.latest, "best": self.best}[which]
            step = manager.latest_step() if which == "latest" else manager.best_step()
        if step is None:
            kept = sorted({*self.latest.all_steps(), *self.best.all_steps()})
            raise FileNotFoundError(f"no {which} checkpoint in {manager.directory.parent} (steps kept: {kept})")
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, target)
        return manager.restore(step, args=ocp.args.StandardRestore(abstract))

    def close(self) -> None:
        """Wait for pending saves and release the managers."""
        for manager in (self.latest, self.best):
            manager.wait_until_finished()
            manager.close()
