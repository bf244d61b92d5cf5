"""Read a CrossTask release from disk (Zhukov et al., CVPR 2019) and cut it into planning windows.

The layout, as the official zips unpack under a data root:

    ROOT/crosstask_release/tasks_primary.txt    6-line cards: id, name, URL, step count, steps (comma-separated), blank
    ROOT/crosstask_release/videos.csv           task,vid,url (no header); videos_val.csv lists the official test videos
    ROOT/crosstask_release/annotations/T_V.csv  step,start,end (1-based step of task T's card, float seconds, no header)
    ROOT/crosstask_features/V.npy               [n_seconds, D] float per-second features (D = 3200 in the release)

Annotation quirks, and what is done with them: segment lines are sorted by start time (ties keep file order), so an
unsorted file reads as its timeline; overlapping segments are kept, each observation taken at its own start (the goal at
the end of the window's last step in start order); a repeated step is a step like any other, so a plan may repeat it.
Segments that start at or after the last feature second are dropped, and a segment that runs past it is clamped.
Real messiness is skipped and counted in a LoadReport; malformed input raises ReleaseFormatError naming file and line.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from plate_jax.data.pipeline import LoadReport, PlanningSet

VOCABULARIES = ("merged", "task_specific")
PROTOCOLS = ("random", "official", "file")


class ReleaseFormatError(ValueError):
    """A release file does not have the format CrossTask's does; the message names the file and line."""


@dataclasses.dataclass(frozen=True)
class Task:
    id: str
    name: str
    url: str
    steps: tuple[str, ...]  # the card's step names, in canonical order
    actions: tuple[int, ...]  # the action id of each step in the release's vocabulary


@dataclasses.dataclass(frozen=True)
class Video:
    vid: str
    task: int  # index into Release.tasks
    actions: np.ndarray  # [S] int32 action ids, in start order
    starts: np.ndarray  # [S] float64 seconds
    ends: np.ndarray  # [S] float64 seconds
    features: Path | None = None  # the .npy file; None when read without features
    num_seconds: int | None = None  # rows of the feature file


@dataclasses.dataclass(frozen=True)
class Release:
    root: Path
    vocabulary: str
    tasks: tuple[Task, ...]
    action_names: tuple[str, ...]
    videos: tuple[Video, ...]
    official_test: frozenset[str]  # vids listed in videos_val.csv
    feature_dim: int | None
    report: LoadReport

    def video_index(self) -> dict[str, int]:
        return {video.vid: i for i, video in enumerate(self.videos)}


@dataclasses.dataclass(frozen=True)
class Split:
    """Disjoint train / validation / test video ids, and what the split could not place."""

    train: tuple[str, ...]
    val: tuple[str, ...]
    test: tuple[str, ...]
    report: LoadReport = dataclasses.field(default_factory=LoadReport)

    def __post_init__(self):
        parts = {"train": self.train, "val": self.val, "test": self.test}
        for name, ids in parts.items():
            if len(set(ids)) != len(ids):
                raise AssertionError(f"split {name} lists a video twice")
        for a, b in (("train", "val"), ("train", "test"), ("val", "test")):
            shared = set(parts[a]) & set(parts[b])
            if shared:
                raise AssertionError(f"videos in both {a} and {b}: {sorted(shared)[:5]}")


def release_dir(root: str | Path) -> Path:
    """The folder holding tasks_primary.txt: ROOT/crosstask_release, or ROOT itself."""
    root = Path(root)
    for candidate in (root / "crosstask_release", root):
        if (candidate / "tasks_primary.txt").is_file():
            return candidate
    raise FileNotFoundError(
        f"no CrossTask release under {root}: expected {root / 'crosstask_release' / 'tasks_primary.txt'}"
    )


def read_annotations(root: str | Path, *, vocabulary: str = "merged") -> Release:
    """The tasks, the vocabulary and every annotated video of a release, without features."""
    if vocabulary not in VOCABULARIES:
        raise ValueError(f"vocabulary must be one of {VOCABULARIES}, got {vocabulary!r}")
    rdir = release_dir(root)
    report = LoadReport()
    tasks, action_names = _build_vocabulary(_read_task_cards(rdir / "tasks_primary.txt"), vocabulary)
    task_index = {task.id: i for i, task in enumerate(tasks)}

    listed = _read_video_list(rdir / "videos.csv")
    official_path = rdir / "videos_val.csv"
    official = _read_video_list(official_path) if official_path.is_file() else []
    videos, seen, placed = [], set(), {}
    for task_id, vid in listed + official:
        if (task_id, vid) in seen:
            continue
        seen.add((task_id, vid))
        if task_id not in task_index:
            report.skip("video of a task not in tasks_primary.txt", f"{task_id}_{vid}")
            continue
        path = rdir / "annotations" / f"{task_id}_{vid}.csv"
        if not path.is_file():
            report.skip("video without annotations", f"{task_id}_{vid}")
            continue
        if vid in placed:
            report.skip("video annotated under a second task", f"{task_id}_{vid} (kept {placed[vid]}_{vid})")
            continue
        placed[vid] = task_id
        task = tasks[task_index[task_id]]
        steps, starts, ends = _read_annotation(path, len(task.steps))
        actions = np.asarray([task.actions[s] for s in steps], np.int32).reshape(-1)
        videos.append(Video(vid, task_index[task_id], actions, starts, ends))

    annotation_dir = rdir / "annotations"
    listed_keys = {f"{t}_{v}" for t, v in seen}
    for path in sorted(annotation_dir.glob("*.csv")) if annotation_dir.is_dir() else ():
        if path.stem not in listed_keys:
            report.skip("annotation file of a video not in videos.csv", path.stem)

    report.kept.append(
        f"{rdir}: {len(tasks)} tasks, {sum(len(t.steps) for t in tasks)} steps, "
        f"{len(action_names)} actions ({vocabulary}), {len(videos)} annotated videos"
    )
    official_test = frozenset(vid for _, vid in official)
    return Release(rdir, vocabulary, tasks, action_names, tuple(videos), official_test, None, report)


def load_release(root: str | Path, *, features_dir: str | Path | None = None, vocabulary: str = "merged") -> Release:
    """A release with its features: videos whose feature file is missing or unreadable are skipped and counted.

    `features_dir` defaults to ROOT/crosstask_features. Only each file's header is read here; build_windows
    memory-maps the files and reads just the rows its windows need.
    """
    annotations = read_annotations(root, vocabulary=vocabulary)
    features_dir = Path(features_dir) if features_dir is not None else Path(root) / "crosstask_features"
    if not features_dir.is_dir():
        raise FileNotFoundError(f"features directory {features_dir} does not exist (expected <vid>.npy files)")
    report = annotations.report
    videos, feature_dim = [], None
    for video in annotations.videos:
        path = features_dir / f"{video.vid}.npy"
        if not path.is_file():
            report.skip("video without features", video.vid)
            continue
        shape = _feature_shape(path)
        if shape is None:
            report.skip("unreadable feature file", video.vid)
            continue
        num_seconds, dim = shape
        if feature_dim is None:
            feature_dim = dim
        elif dim != feature_dim:
            raise ReleaseFormatError(f"{path}: features have dimension {dim}, expected {feature_dim} like the others")
        if num_seconds == 0:
            report.skip("empty feature file", video.vid)
            continue
        keep = video.starts < num_seconds
        for line in np.flatnonzero(~keep):
            report.skip("segment past the end of the video", f"{video.vid} segment {line + 1}")
        videos.append(
            dataclasses.replace(
                video,
                actions=video.actions[keep],
                starts=video.starts[keep],
                ends=np.minimum(video.ends[keep], num_seconds),
                features=path,
                num_seconds=num_seconds,
            )
        )
    report.kept.append(f"{features_dir}: features of {len(videos)} videos, dimension {feature_dim}")
    return dataclasses.replace(annotations, videos=tuple(videos), feature_dim=feature_dim)


def make_split(
    release: Release,
    protocol: str = "random",
    *,
    seed: int = 0,
    test_fraction: float = 0.3,
    val_fraction: float = 0.1,
    train_file: str | Path | None = None,
    test_file: str | Path | None = None,
) -> Split:
    """Train / validation / test video ids under one protocol.

    random: the paper's per-task random split, `test_fraction` of each task's videos in test, drawn with `seed`.
    official: test = the videos of videos_val.csv (the PlaTe / SCHEMA protocol).
    file: test (and, if given, train) from published split files, JSON [{vid, task, ...}] or CSV `task,vid`;
        without a train file, train is every other video.
    Validation is `val_fraction` of each task's training videos, drawn with `seed`; model selection uses it, never test.
    """
    report = LoadReport()
    available = {video.vid for video in release.videos}
    if protocol == "random":
        test = _per_task_sample(release, available, test_fraction, seed)
        train = available - test
    elif protocol == "official":
        test = release.official_test & available
        train = available - test
    elif protocol == "file":
        if test_file is None:
            raise ValueError("protocol 'file' needs test_file (and optionally train_file)")
        test = _read_split_file(test_file, available, report)
        train = _read_split_file(train_file, available, report) if train_file is not None else available - test
        for vid in sorted(available - train - test):
            report.skip("video in neither split file", vid)
    else:
        raise ValueError(f"protocol must be one of {PROTOCOLS}, got {protocol!r}")
    val = _per_task_sample(release, train, val_fraction, seed + 1)
    order = release.video_index()
    split = Split(*(tuple(sorted(ids, key=order.__getitem__)) for ids in (train - val, val, test)), report)
    report.kept.append(
        f"split {protocol}: {len(split.train)} train, {len(split.val)} validation, {len(split.test)} test videos"
    )
    return split


def build_windows(release: Release, vids: Iterable[str], horizon: int, *, delta: float = 2.0) -> PlanningSet:
    """Every run of `horizon` consecutive steps of each video, as planning problems.

    o_t is the mean of the feature rows whose second's midpoint lies in [start_t - delta/2, start_t + delta/2), and
    o_{T+1} = o_g the same around the end of step T; windows are clamped to the video and hold at least one row.
    Videos with fewer than `horizon` steps, or whose needed rows are not finite, are skipped and counted.
    """
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    if release.feature_dim is None:
        raise ValueError("build_windows needs a release loaded with features (load_release)")
    index = release.video_index()
    report = LoadReport()
    obs, actions, task, video_ids = [], [], [], []
    for vid in vids:
        if vid not in index:
            raise KeyError(f"video {vid!r} is not in the release loaded from {release.root}")
        video = release.videos[index[vid]]
        num_windows = len(video.actions) - horizon + 1
        if num_windows < 1:
            report.skip(f"video with fewer than T={horizon} steps", vid)
            continue
        starts_SxD, ends_SxD = _step_observations(video, delta)
        if not (np.isfinite(starts_SxD).all() and np.isfinite(ends_SxD).all()):
            report.skip("video with non-finite features", vid)
            continue
        steps_WxT = np.arange(num_windows)[:, None] + np.arange(horizon)
        obs.append(np.concatenate([starts_SxD[steps_WxT], ends_SxD[steps_WxT[:, -1:]]], 1).astype(np.float32))
        actions.append(np.asarray(video.actions, np.int32)[steps_WxT])
        task += [video.task] * num_windows
        video_ids += [index[vid]] * num_windows
    dim = release.feature_dim
    planning_set = PlanningSet(
        obs=np.concatenate(obs) if obs else np.zeros((0, horizon + 1, dim), np.float32),
        actions=np.concatenate(actions) if actions else np.zeros((0, horizon), np.int32),
        task=np.asarray(task, np.int32),
        video=np.asarray(video_ids, np.int32),
        action_names=release.action_names,
        task_names=tuple(t.name for t in release.tasks),
        video_names=tuple(v.vid for v in release.videos),
        report=report,
    )
    report.kept.append(f"T={horizon}: {len(planning_set)} windows from {len(set(video_ids))} videos")
    return planning_set


def window_rows(center: float, delta: float, num_seconds: int) -> tuple[int, int]:
    """Rows [lo, hi) whose second's midpoint r + 0.5 is in [center - delta/2, center + delta/2), clamped, non-empty."""
    lo = math.ceil(center - delta / 2 - 0.5)
    hi = math.ceil(center + delta / 2 - 0.5)
    lo = min(max(lo, 0), num_seconds - 1)
    return lo, min(max(hi, lo + 1), num_seconds)


def _step_observations(video: Video, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """Mean features around each step's start and around each step's end: two [S, D] arrays."""
    features = np.load(video.features, mmap_mode="r", allow_pickle=False)
    n = video.num_seconds

    def around(centers: np.ndarray) -> np.ndarray:
        return np.stack([features[slice(*window_rows(c, delta, n))].mean(0, dtype=np.float64) for c in centers])

    return around(video.starts), around(video.ends)


def _feature_shape(path: Path) -> tuple[int, int] | None:
    """(n_seconds, D) from a feature file's header; None if it cannot be read. Never unpickles."""
    try:
        with path.open("rb") as f:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, _, dtype = np.lib.format.read_array_header_1_0(f)
            elif version == (2, 0):
                shape, _, dtype = np.lib.format.read_array_header_2_0(f)
            else:
                return None
            header_end = f.tell()
    except (OSError, ValueError, EOFError):
        return None
    if dtype.hasobject:
        raise ReleaseFormatError(f"{path}: holds Python objects (dtype {dtype}); features must be a float array")
    if len(shape) != 2 or not np.issubdtype(dtype, np.floating):
        raise ReleaseFormatError(f"{path}: expected a [n_seconds, D] float array, got shape {shape} dtype {dtype}")
    if path.stat().st_size < header_end + math.prod(shape) * dtype.itemsize:
        return None  # truncated
    return shape


def _read_task_cards(path: Path) -> list[tuple[str, str, str, tuple[str, ...]]]:
    """(id, name, url, steps) per 6-line card of tasks_primary.txt."""
    lines = path.read_text(encoding="utf-8").splitlines()
    cards, i = [], 0
    while i < len(lines):
        if not lines[i].strip():
            i += 1
            continue
        if i + 5 > len(lines):
            raise ReleaseFormatError(f"{path}:{i + 1}: task card cut short, expected id, name, URL, count, steps")
        task_id, name, url, count, steps = (line.strip() for line in lines[i : i + 5])
        if not task_id.isdigit():
            raise ReleaseFormatError(f"{path}:{i + 1}: task id must be a number, got {task_id!r}")
        if not count.isdigit():
            raise ReleaseFormatError(f"{path}:{i + 4}: step count must be a number, got {count!r}")
        names = tuple(s.strip() for s in steps.split(","))
        if not all(names):
            raise ReleaseFormatError(f"{path}:{i + 5}: empty step name in {steps!r}")
        if len(names) != int(count):
            raise ReleaseFormatError(f"{path}:{i + 5}: card says {count} steps but lists {len(names)}")
        if any(card[0] == task_id for card in cards):
            raise ReleaseFormatError(f"{path}:{i + 1}: task {task_id} has a second card")
        if i + 5 < len(lines) and lines[i + 5].strip():
            raise ReleaseFormatError(f"{path}:{i + 6}: expected a blank line after the card of task {task_id}")
        cards.append((task_id, name, url, names))
        i += 6
    if not cards:
        raise ReleaseFormatError(f"{path}: no task cards")
    return cards


def _build_vocabulary(cards, vocabulary: str) -> tuple[tuple[Task, ...], tuple[str, ...]]:
    """Merged: one action per distinct step name, in order of first appearance. Task-specific: one per (task, step)."""
    names: dict[str, int] = {}
    tasks = []
    for task_id, task_name, url, steps in cards:
        keys = steps if vocabulary == "merged" else [f"{step} ({task_name})" for step in steps]
        actions = tuple(names.setdefault(key, len(names)) for key in keys)
        tasks.append(Task(task_id, task_name, url, steps, actions))
    return tuple(tasks), tuple(names)


def _read_video_list(path: Path) -> list[tuple[str, str]]:
    """(task id, vid) per line of videos.csv / videos_val.csv."""
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist (expected task,vid,url lines)")
    entries = []
    with path.open(newline="", encoding="utf-8") as f:
        for number, row in enumerate(csv.reader(f), start=1):
            if not row or not "".join(row).strip():
                continue
            if len(row) != 3 or not row[0].strip().isdigit() or not row[1].strip():
                raise ReleaseFormatError(f"{path}:{number}: expected task,vid,url, got {','.join(row)!r}")
            entries.append((row[0].strip(), row[1].strip()))
    return entries


def _read_annotation(path: Path, num_steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """0-based step indices, starts and ends of one annotation file, sorted by start (ties in file order)."""
    rows = []
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if not line.strip():
            continue
        fields = line.split(",")
        try:
            if len(fields) != 3:
                raise ValueError
            step, start, end = int(fields[0]), float(fields[1]), float(fields[2])
        except ValueError:
            raise ReleaseFormatError(f"{path}:{number}: expected step,start,end, got {line!r}") from None
        if not 1 <= step <= num_steps:
            raise ReleaseFormatError(f"{path}:{number}: step {step} is outside the task's card (1..{num_steps})")
        if not (math.isfinite(start) and math.isfinite(end) and 0 <= start <= end):
            raise ReleaseFormatError(f"{path}:{number}: expected 0 <= start <= end, got start {start}, end {end}")
        rows.append((start, number, step - 1, end))
    rows.sort()
    steps = np.asarray([r[2] for r in rows], np.int32)
    return steps, np.asarray([r[0] for r in rows], np.float64), np.asarray([r[3] for r in rows], np.float64)


def _per_task_sample(release: Release, ids: set[str], fraction: float, seed: int) -> set[str]:
    """round(fraction * n) of each task's videos among `ids`, drawn with `seed`."""
    if not 0 <= fraction < 1:
        raise ValueError(f"split fractions must lie in [0, 1), got {fraction}")
    rng = np.random.default_rng(seed)
    chosen: set[str] = set()
    for t in range(len(release.tasks)):
        members = sorted(v.vid for v in release.videos if v.task == t and v.vid in ids)
        count = round(fraction * len(members))
        chosen.update(members[i] for i in rng.permutation(len(members))[:count])
    return chosen


def _read_split_file(path: str | Path, available: set[str], report: LoadReport) -> set[str]:
    """The vids of a published split file; entries for videos the release did not load are counted, not kept."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"split file {path} does not exist")
    vids: list[str] = []
    if path.suffix == ".json":
        entries = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(entries, list):
            raise ReleaseFormatError(f"{path}: expected a JSON list of {{vid, task}} objects")
        for number, entry in enumerate(entries):
            if not isinstance(entry, dict) or not isinstance(entry.get("vid"), str):
                raise ReleaseFormatError(f"{path}: entry {number} is not an object with a string 'vid': {entry!r}")
            vids.append(entry["vid"])
    else:
        with path.open(newline="", encoding="utf-8") as f:
            for number, row in enumerate(csv.reader(f), start=1):
                if not row:
                    continue
                if len(row) < 2 or not row[1].strip():
                    raise ReleaseFormatError(f"{path}:{number}: expected task,vid, got {','.join(row)!r}")
                vids.append(row[1].strip())
    kept = set()
    for vid in vids:
        if vid in available:
            kept.add(vid)
        else:
            report.skip(f"{path.name} entry not in the loaded release", vid)
    return kept
