"""Read a CrossTask release from disk (Zhukov et al., CVPR 2019): its tasks, vocabulary, annotated videos and features.

Splits (splits.py) and planning windows (windows.py) are cut from the Release read here.

The layout, as the official zips unpack under a data root:

    ROOT/crosstask_release/tasks_primary.txt    6-line cards: id, name, URL, step count, steps (comma-separated), blank
    ROOT/crosstask_release/videos.csv           task,vid,url (no header); videos_val.csv lists the official test videos
    ROOT/crosstask_release/annotations/T_V.csv  step,start,end (1-based step of task T's card, float seconds, no header)
    ROOT/crosstask_features/V.npy               [n_seconds, O] float per-second features (O = 3200 in the release)

Annotation quirks, and what is done with them: segment lines are sorted by start time (ties keep file order), so an
unsorted file reads as its timeline; overlapping segments are kept, each observation taken at its own start (the goal at
the end of the window's last step in start order); a repeated step is a step like any other, so a plan may repeat it.
Segments that start at or after the last feature second are dropped, and a segment that runs past it is clamped.
Real messiness is skipped and counted in a LoadReport; malformed input raises ReleaseFormatError naming file and line.
"""

from __future__ import annotations

import collections
import csv
import dataclasses
import math
from pathlib import Path

import numpy as np

from plate_jax.data.pipeline import LoadReport

VOCABULARIES = ("merged", "task_specific")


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
    actions: np.ndarray  # [A] int32 action ids of the A annotated segments, in start order
    starts: np.ndarray  # [A] float64 seconds
    ends: np.ndarray  # [A] float64 seconds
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
    annotated: tuple[tuple[str, int], ...]  # (vid, task) of every annotated video, features loaded or not

    def video_index(self) -> dict[str, int]:
        return {video.vid: i for i, video in enumerate(self.videos)}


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
    annotated = tuple((video.vid, video.task) for video in videos)
    return Release(rdir, vocabulary, tasks, action_names, tuple(videos), official_test, None, report, annotated)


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
    if not annotations.videos:
        raise FileNotFoundError(
            f"no annotated video in {annotations.root / 'annotations'} (expected TASK_VID.csv files for the videos "
            f"of videos.csv):\n{report}"
        )
    shapes = {}
    for video in annotations.videos:
        path = features_dir / f"{video.vid}.npy"
        if not path.is_file():
            report.skip("video without features", video.vid)
        elif (shape := _feature_shape(path)) is None:
            report.skip("unreadable feature file", video.vid)
        elif shape[0] == 0:
            report.skip("empty feature file", video.vid)
        else:
            shapes[video.vid] = shape
    if not shapes:
        raise FileNotFoundError(
            f"no video of {annotations.root} has a readable feature file in {features_dir} "
            f"(expected <vid>.npy files):\n{report}"
        )
    widths = collections.Counter(dim for _, dim in shapes.values())
    feature_dim = widths.most_common(1)[0][0]
    odd = [f"{features_dir / vid}.npy ({dim})" for vid, (_, dim) in shapes.items() if dim != feature_dim]
    if odd:
        raise ReleaseFormatError(
            f"{len(odd)} feature files have a width other than the {feature_dim} of the other {widths[feature_dim]}: "
            + ", ".join(odd[:5])
            + (" ..." if len(odd) > 5 else "")
        )
    videos = []
    for video in annotations.videos:
        if video.vid not in shapes:
            continue
        num_seconds = shapes[video.vid][0]
        keep = video.starts < num_seconds
        for line in np.flatnonzero(~keep):
            report.skip("segment past the end of the video", f"{video.vid} segment {line + 1}")
        videos.append(
            dataclasses.replace(
                video,
                actions=video.actions[keep],
                starts=video.starts[keep],
                ends=np.minimum(video.ends[keep], num_seconds),
                features=features_dir / f"{video.vid}.npy",
                num_seconds=num_seconds,
            )
        )
    report.kept.append(f"{features_dir}: features of {len(videos)} videos, dimension {feature_dim}")
    return dataclasses.replace(annotations, videos=tuple(videos), feature_dim=feature_dim)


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
