"""The data contract shared by every source (PlanningSet, LoadReport) and deterministic batching.

Batch order is a function of (seed, epoch) only, so a resumed run sees exactly the batches an uninterrupted one would.
A global batch is split first across processes (each loads only its rows) and then across local devices.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import numpy as np

Batch = dict[str, np.ndarray]
BATCH_KEYS = ("obs", "actions", "task", "video")


@dataclasses.dataclass
class LoadReport:
    """What a loader kept (one line each) and what it skipped, by reason, with the names of the skipped items."""

    kept: list[str] = dataclasses.field(default_factory=list)
    skipped: dict[str, list[str]] = dataclasses.field(default_factory=dict)

    def skip(self, reason: str, name: str) -> None:
        self.skipped.setdefault(reason, []).append(name)

    def count(self, reason: str) -> int:
        return len(self.skipped.get(reason, ()))

    def merged(self, other: LoadReport) -> LoadReport:
        skipped = {reason: list(names) for reason, names in self.skipped.items()}
        for reason, names in other.skipped.items():
            skipped.setdefault(reason, []).extend(names)
        return LoadReport(self.kept + other.kept, skipped)

    def __str__(self) -> str:
        lines = ["load report:", *(f"  {line}" for line in self.kept)]
        if not self.skipped:
            lines.append("  nothing skipped")
        for reason, names in self.skipped.items():
            examples = ", ".join(names[:3]) + (", ..." if len(names) > 3 else "")
            lines.append(f"  skipped {len(names):6d}  {reason}  ({examples})")
        return "\n".join(lines)


@dataclasses.dataclass(frozen=True)
class PlanningSet:
    """N planning problems: observations o_1..o_T and the goal o_{T+1}, and the T expert actions between them."""

    obs: np.ndarray  # [N, T+1, *obs_shape] float32 features or uint8 images; obs[:, -1] is the goal
    actions: np.ndarray  # [N, T] int32 in [0, num_actions)
    task: np.ndarray  # [N] int32 index into task_names
    video: np.ndarray  # [N] int32 index into video_names
    action_names: tuple[str, ...]
    task_names: tuple[str, ...]
    video_names: tuple[str, ...]
    report: LoadReport = dataclasses.field(default_factory=LoadReport)
    views: np.ndarray | None = None  # [N, J, T+1, *obs_shape]: J temporally jittered views (windows.build_windows)

    def __post_init__(self):
        n, horizon = self.actions.shape
        expected = {"obs": (n, horizon + 1), "task": (n,), "video": (n,)}
        if self.views is not None:
            expected["views"] = (n, self.views.shape[1], horizon + 1)
        for key, shape in expected.items():
            got = getattr(self, key).shape[: len(shape)]
            if got != shape:
                raise ValueError(f"PlanningSet.{key} has leading shape {got}, expected {shape} (N={n}, T={horizon})")
        if n and not (self.actions.min() >= 0 and self.actions.max() < len(self.action_names)):
            raise ValueError(f"PlanningSet.actions must lie in [0, {len(self.action_names)})")

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def horizon(self) -> int:
        return self.actions.shape[1]

    @property
    def num_actions(self) -> int:
        return len(self.action_names)

    @property
    def obs_shape(self) -> tuple[int, ...]:
        return self.obs.shape[2:]

    def arrays(self) -> Batch:
        return {key: getattr(self, key) for key in BATCH_KEYS}

    def subset(self, index: np.ndarray) -> PlanningSet:
        """The problems at `index` (an int array or a boolean mask), names and report kept."""
        views = None if self.views is None else self.views[index]
        return dataclasses.replace(self, **{key: getattr(self, key)[index] for key in BATCH_KEYS}, views=views)


def epoch_order(num_examples: int, seed: int, epoch: int) -> np.ndarray:
    """The permutation of examples for one epoch: a function of (seed, epoch) only."""
    return np.random.default_rng([seed, epoch]).permutation(num_examples)


def batches(
    windows: PlanningSet,
    batch_size: int,
    *,
    seed: int,
    epoch: int,
    shuffle: bool = True,
    drop_remainder: bool = True,
    process_index: int = 0,
    process_count: int = 1,
) -> Iterator[Batch]:
    """Batches of one epoch: of each global batch of `batch_size`, the rows p*B/P .. (p+1)*B/P of process p (all
    rows for one process), gathered alone. Without `drop_remainder` the last batch may be smaller. A set with
    jittered views gives each observation of a window from a view drawn at random (the unshifted one included),
    a function of (seed, epoch) too."""
    if batch_size <= 0:
        raise ValueError(f"batch_size must be positive, got {batch_size}")
    if batch_size % process_count:
        raise ValueError(f"global batch of {batch_size} does not split evenly over {process_count} processes")
    if process_count > 1 and not drop_remainder:
        raise ValueError("batches split over processes must drop the remainder (every process needs a full share)")
    order = epoch_order(len(windows), seed, epoch) if shuffle else np.arange(len(windows))
    stop = len(order) - len(order) % batch_size if drop_remainder else len(order)
    share = batch_size // process_count
    arrays = windows.arrays()
    for begin in range(0, stop, batch_size):
        rows = slice(process_index * share, (process_index + 1) * share)
        index = order[begin : begin + batch_size][rows]
        batch = {key: value[index] for key, value in arrays.items()}
        if windows.views is not None:
            num_views, slots = windows.views.shape[1] + 1, windows.horizon + 1
            view_BxN = np.random.default_rng([seed, epoch, begin]).integers(0, num_views, (batch_size, slots))[rows]
            views_BxJxN = np.concatenate([batch["obs"][:, None], windows.views[index]], 1)
            batch["obs"] = views_BxJxN[np.arange(len(index))[:, None], view_BxN[: len(index)], np.arange(slots)]
        yield batch


def device_split(batch: Batch, num_devices: int) -> Batch:
    """Reshape every array [B, ...] to [num_devices, B / num_devices, ...] for pmap-style data parallelism."""
    size = _leading_size(batch)
    if size % num_devices:
        raise ValueError(f"batch of {size} does not split evenly over {num_devices} devices")
    return {key: value.reshape(num_devices, size // num_devices, *value.shape[1:]) for key, value in batch.items()}


def _leading_size(batch: Batch) -> int:
    sizes = {value.shape[0] for value in batch.values()}
    if len(sizes) != 1:
        raise ValueError(f"batch arrays disagree on their leading size: {sorted(sizes)}")
    return sizes.pop()
