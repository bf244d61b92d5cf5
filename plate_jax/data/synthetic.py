"""Procedural-video worlds written as CrossTask releases, so the one loader reads them and real releases alike.

A world has tasks that are step graphs over a shared action vocabulary (a canonical order; videos skip optional steps,
swap neighbours, repeat steps, idle between steps, and vary durations). Per-second features are a sum of
    action_weight * A[current action]          what is happening now (zero between steps)
  + state_weight  * sum_{done steps} S[a]      the world state: which steps are done
  + task_weight   * K[task]                    the scene of the task
  + appearance_gap * (low-rank per-video offset) lighting, camera, kitchen: the gap between videos
  + noise * N(0, 1) per second.
Lookalike pairs of steps of one task get near-identical A and S, so only context tells them apart (the paper's
"add flour" vs "add sugar"). The per-video offset dominates raw distances, so nearest-neighbour retrieval on (o_1, o_g)
is weak, while a learned encoder that compares o_t with o_g (same video, same offset) can cancel it.

    python -m plate_jax.data.synthetic --out DIR                       # the default world
    python -m plate_jax.data.synthetic --out DIR --annotations ROOT    # features for a real release's annotations
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import os
import shutil
import tempfile
import zlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from tqdm import tqdm

from plate_jax.data import crosstask
from plate_jax.data.windows import build_windows

VERBS = (
    "add", "pour", "cut", "stir", "mix", "place", "remove", "attach", "spread", "press", "fold", "heat", "wash",
    "peel", "season", "tighten", "sand", "paint", "fill", "drain", "roll", "whisk", "slice", "measure",
)  # fmt: skip
OBJECTS = (
    "flour", "sugar", "water", "milk", "egg", "butter", "dough", "salt", "oil", "sauce", "lemon", "onion", "shelf",
    "bolt", "wheel", "board", "cup", "lid", "glue", "tire", "rice", "meat", "cheese", "batter", "frame", "screw",
)  # fmt: skip
BASE_TASK_ID = 100001


@dataclasses.dataclass(frozen=True)
class WorldConfig:
    """The structure of a world: tasks, their steps, and how videos vary around the canonical order."""

    num_tasks: int = 12
    num_actions: int = 64  # shared vocabulary; fewer than the tasks' steps in all, so some steps recur across tasks
    min_steps: int = 5  # steps per task card
    max_steps: int = 9
    videos_per_task: int = 60
    official_test_fraction: float = 0.15  # listed in videos_val.csv (CrossTask: 360 of 2,750)
    optional_fraction: float = 0.25  # steps that are optional in their task
    skip_prob: float = 0.5  # an optional step is left out of a video
    swap_prob: float = 0.15  # two neighbouring steps swap
    repeat_prob: float = 0.05  # a step is done twice in a row
    overlap_prob: float = 0.05  # a step starts before the previous one ends
    min_step_seconds: float = 2.0
    max_step_seconds: float = 8.0
    max_background_seconds: float = 4.0  # idle time before, between and after steps
    unsorted_prob: float = 0.02  # an annotation file lists its lines out of order (the release has such files)
    seed: int = 0


@dataclasses.dataclass(frozen=True)
class FeatureConfig:
    """How observations look: the weights of the feature components, the appearance gap, the noise."""

    feature_dim: int = 3200
    action_weight: float = 1.0
    state_weight: float = 0.2
    task_weight: float = 0.5
    appearance_gap: float = 3.0  # std of each per-video offset coefficient
    appearance_rank: int = 8  # the offsets span this many directions
    noise: float = 3.0
    lookalike_pairs: int = 8  # pairs of steps of one task that look alike
    lookalike_distance: float = 0.1  # how far apart the look-alike embeddings are (1 = unrelated)
    max_tail_seconds: float = 10.0  # video time after the last annotated step
    seed: int = 0


def generate_world(out: str | Path, world: WorldConfig = WorldConfig(), features: FeatureConfig = FeatureConfig()):
    """Write a world as OUT/crosstask_release + OUT/crosstask_features. Atomic: OUT is complete or absent."""
    out = Path(out)
    if out.exists():
        raise FileExistsError(f"{out} already exists; choose a new folder or delete it")
    with staged(out) as staging:
        _write_release(staging / "crosstask_release", world)
        synthesize_features(staging, staging / "crosstask_features", features)
    return out


@contextlib.contextmanager
def staged(out: Path) -> Iterator[Path]:
    """A fresh folder beside OUT to write into, renamed to OUT when the block completes and removed in any case, so
    OUT is complete or absent. If another process (one of a multi-process run) published OUT first, with the same
    deterministic content, theirs is kept."""
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        yield staging
        try:
            os.replace(staging, out)
        except OSError:
            if not out.is_dir():
                raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def synthesize_features(
    release_root: str | Path, out_dir: str | Path, config: FeatureConfig = FeatureConfig(), *, progress: bool = False
) -> None:
    """Write <vid>.npy [n_seconds, D] float32 for every annotated video of a release: real steps, generated looks.

    Each video's features depend only on (config, vid), so any subset of a release gets the same files.
    """
    release = crosstask.read_annotations(release_root, vocabulary="merged")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    basis = FeatureBasis.draw(release, config)
    for video in tqdm(release.videos, desc="features", disable=not progress):
        rng = np.random.default_rng([config.seed, zlib.crc32(video.vid.encode())])
        tmp = out_dir / f".{video.vid}.npy.tmp"
        with tmp.open("wb") as f:
            np.save(f, basis.render(video, rng, config), allow_pickle=False)
        os.replace(tmp, out_dir / f"{video.vid}.npy")


@dataclasses.dataclass(frozen=True)
class FeatureBasis:
    """The random directions a world's features are made of, and which action pairs look alike."""

    action_VxO: np.ndarray
    state_VxO: np.ndarray
    task_JxO: np.ndarray
    appearance_ZxO: np.ndarray
    lookalikes: tuple[tuple[int, int], ...]

    @classmethod
    def draw(cls, release: crosstask.Release, config: FeatureConfig) -> FeatureBasis:
        rng = np.random.default_rng([config.seed, len(release.action_names), len(release.tasks)])
        num_actions, dim = len(release.action_names), config.feature_dim
        action, state = (rng.standard_normal((num_actions, dim), np.float32) for _ in range(2))
        lookalikes = tuple(lookalike_pairs(release.tasks, config.lookalike_pairs, rng))
        for a, b in lookalikes:
            for table in (action, state):
                table[b] = table[a] + config.lookalike_distance * rng.standard_normal(dim, np.float32)
        task = rng.standard_normal((len(release.tasks), dim), np.float32)
        appearance = rng.standard_normal((config.appearance_rank, dim), np.float32)
        return cls(action, state, task, appearance, lookalikes)

    def render(self, video: crosstask.Video, rng: np.random.Generator, config: FeatureConfig) -> np.ndarray:
        last_end = float(video.ends.max()) if len(video.ends) else 0.0
        num_seconds = max(1, math.ceil(last_end + rng.uniform(0, config.max_tail_seconds)))
        mid_U = np.arange(num_seconds) + 0.5
        active_UxA = (video.starts[None] <= mid_U[:, None]) & (mid_U[:, None] < video.ends[None])
        done_UxA = video.ends[None] <= mid_U[:, None]
        # The current action is the latest-started active segment; the state is the set of finished actions.
        current_U = np.where(active_UxA.any(1), video.actions[np.argmax(np.cumsum(active_UxA, 1), 1)], -1)
        done_UxV = np.zeros((num_seconds, len(self.action_VxO)), np.float32)
        for s, a in enumerate(video.actions):
            done_UxV[done_UxA[:, s], a] = 1.0
        features = config.noise * rng.standard_normal((num_seconds, self.action_VxO.shape[1]), np.float32)
        features += config.state_weight * (done_UxV @ self.state_VxO)
        features += np.where(current_U[:, None] >= 0, config.action_weight * self.action_VxO[current_U], 0)
        offset = config.appearance_gap * rng.standard_normal(len(self.appearance_ZxO), np.float32)
        features += config.task_weight * self.task_JxO[video.task] + offset @ self.appearance_ZxO
        return features.astype(np.float32)


def lookalike_pairs(tasks, count: int, rng: np.random.Generator) -> list[tuple[int, int]]:
    """`count` disjoint pairs (a, b) of actions that are steps of one task; b will look like a."""
    candidates = [(a, b) for task in tasks for i, a in enumerate(task.actions) for b in task.actions[i + 1 :] if a != b]
    pairs, used = [], set()
    for index in rng.permutation(len(candidates)):
        a, b = candidates[index]
        if len(pairs) == count:
            break
        if a not in used and b not in used:
            pairs.append((a, b))
            used.update((a, b))
    return pairs


def _write_release(rdir: Path, world: WorldConfig) -> None:
    """tasks_primary.txt, videos.csv, videos_val.csv and annotations/ of a generated world."""
    rng = np.random.default_rng([world.seed, 7])
    names = _action_names(world.num_actions, rng)
    cards = _task_steps(world, rng)
    (rdir / "annotations").mkdir(parents=True)
    task_text, video_lines, test_lines = [], [], []
    for t, steps in enumerate(cards):
        task_id = str(BASE_TASK_ID + t)
        step_names = [names[a] for a in steps]
        task_text += [task_id, f"Synthetic task {t + 1}: {step_names[0]} ... {step_names[-1]}",
                      f"synthetic://task/{task_id}", str(len(steps)), ",".join(step_names), ""]  # fmt: skip
        optional = rng.random(len(steps)) < world.optional_fraction
        num_test = round(world.official_test_fraction * world.videos_per_task)
        for v in range(world.videos_per_task):
            vid = _video_id(rng)
            line = f"{task_id},{vid},synthetic://video/{vid}"
            video_lines.append(line)
            if v < num_test:
                test_lines.append(line)
            rows = [f"{s + 1},{start:.2f},{end:.2f}" for s, start, end in _video_segments(world, optional, rng)]
            if rng.random() < world.unsorted_prob:
                rows = [rows[i] for i in rng.permutation(len(rows))]
            (rdir / "annotations" / f"{task_id}_{vid}.csv").write_text("\n".join(rows) + "\n")
    (rdir / "tasks_primary.txt").write_text("\n".join(task_text) + "\n")
    (rdir / "videos.csv").write_text("\n".join(video_lines) + "\n")
    (rdir / "videos_val.csv").write_text("\n".join(test_lines) + "\n")


def _action_names(count: int, rng: np.random.Generator) -> list[str]:
    pairs = [f"{verb} {obj}" for verb in VERBS for obj in OBJECTS]
    if count > len(pairs):
        raise ValueError(f"num_actions={count} exceeds the {len(pairs)} names the generator can make")
    return [pairs[i] for i in rng.choice(len(pairs), count, replace=False)]


def _task_steps(world: WorldConfig, rng: np.random.Generator) -> list[list[int]]:
    """Each task's canonical order of action ids. Every action is used; a fifth of them are common across tasks."""
    lengths = rng.integers(world.min_steps, world.max_steps + 1, world.num_tasks)
    if world.num_actions > lengths.sum():
        raise ValueError(f"num_actions={world.num_actions} exceeds the {lengths.sum()} steps of the task cards")
    if world.num_actions < world.max_steps:
        raise ValueError(f"num_actions={world.num_actions} is fewer than max_steps={world.max_steps}")
    tasks: list[list[int]] = [[] for _ in range(world.num_tasks)]
    slots = [t for t, n in enumerate(lengths) for _ in range(n)]
    for a, slot in zip(rng.permutation(world.num_actions), rng.permutation(slots), strict=False):
        tasks[slot].append(int(a))
    weight = np.where(np.arange(world.num_actions) < max(1, world.num_actions // 5), 4.0, 1.0)
    for t, steps in enumerate(tasks):
        while len(steps) < lengths[t]:
            p = weight.copy()
            p[steps] = 0
            steps.append(int(rng.choice(world.num_actions, p=p / p.sum())))
        rng.shuffle(steps)
    return tasks


def _video_segments(world: WorldConfig, optional: np.ndarray, rng: np.random.Generator):
    """(0-based step, start, end) of one video: canonical order with skips, swaps, repeats, idle time and overlaps."""
    order = [s for s in range(len(optional)) if not (optional[s] and rng.random() < world.skip_prob)]
    i = 0
    while i < len(order) - 1:
        if rng.random() < world.swap_prob:
            order[i], order[i + 1] = order[i + 1], order[i]
            i += 1
        i += 1
    order = [s for s in order for _ in range(2 if rng.random() < world.repeat_prob else 1)]
    t, segments = rng.uniform(0, world.max_background_seconds), []
    for s in order:
        duration = rng.uniform(world.min_step_seconds, world.max_step_seconds)
        segments.append((s, t, t + duration))
        t += duration + rng.uniform(0, world.max_background_seconds)
        if rng.random() < world.overlap_prob:
            t -= rng.uniform(0, duration / 2)
    return segments


def _video_id(rng: np.random.Generator) -> str:
    alphabet = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789-_"
    return "".join(alphabet[i] for i in rng.integers(0, len(alphabet), 11))


def _add_fields(parser: argparse.ArgumentParser, cls, prefix: str = "") -> None:
    for field in dataclasses.fields(cls):
        parser.add_argument(f"--{prefix}{field.name.replace('_', '-')}", type=type(field.default), default=None)


def _fields_from(args: argparse.Namespace, cls, prefix: str = ""):
    values = {f.name: getattr(args, prefix.replace("-", "_") + f.name) for f in dataclasses.fields(cls)}
    return cls(**{k: v for k, v in values.items() if v is not None})


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True, type=Path, help="folder to create")
    parser.add_argument("--annotations", type=Path, help="a release root: write features for its annotations only")
    _add_fields(parser, WorldConfig)
    _add_fields(parser, FeatureConfig, prefix="features-")
    args = parser.parse_args(argv)
    features = _fields_from(args, FeatureConfig, prefix="features-")
    try:
        if args.annotations is not None:
            synthesize_features(args.annotations, args.out, features, progress=True)
            release = crosstask.load_release(args.annotations, features_dir=args.out)
        else:
            generate_world(args.out, _fields_from(args, WorldConfig), features)
            release = crosstask.load_release(args.out)
    except (OSError, ValueError) as error:
        raise SystemExit(f"error: {error}") from None
    report = release.report
    for horizon in (3, 4):
        report = report.merged(build_windows(release, [v.vid for v in release.videos], horizon).report)
    print(report)


if __name__ == "__main__":
    main()
