"""Train / validation / test splits of a CrossTask release by video, under the protocols of the literature: the
paper's random per-task split, the official test list (videos_val.csv), or published split files."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import numpy as np

from plate_jax.data.crosstask import Release, ReleaseFormatError
from plate_jax.data.pipeline import LoadReport

PROTOCOLS = ("random", "official", "file")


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
    Both random draws are over the release's annotated videos (Release.annotated), then kept to those with features:
    a video whose feature file is missing leaves its part, and no other video moves.
    """
    report = LoadReport()
    available = {video.vid for video in release.videos}
    if protocol == "random":
        test = _per_task_sample(release, set(dict(release.annotated)), test_fraction, seed)
        train = set(dict(release.annotated)) - test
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
    parts = ((train - val) & available, val & available, test & available)
    split = Split(*(tuple(sorted(ids, key=order.__getitem__)) for ids in parts), report)
    report.kept.append(
        f"split {protocol}: {len(split.train)} train, {len(split.val)} validation, {len(split.test)} test videos"
    )
    return split


def _per_task_sample(release: Release, ids: set[str], fraction: float, seed: int) -> set[str]:
    """round(fraction * n) of each task's annotated videos among `ids`, drawn with `seed`."""
    if not 0 <= fraction < 1:
        raise ValueError(f"split fractions must lie in [0, 1), got {fraction}")
    rng = np.random.default_rng(seed)
    chosen: set[str] = set()
    for t in range(len(release.tasks)):
        members = sorted(vid for vid, task in release.annotated if task == t and vid in ids)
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
