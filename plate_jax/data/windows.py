"""Planning windows: every run of T consecutive annotated steps of a video, with its observations averaged from the
per-second features around the steps' starts and the last step's end."""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from plate_jax.data.crosstask import Release, Video
from plate_jax.data.pipeline import LoadReport, PlanningSet


def build_windows(
    release: Release, vids: Iterable[str], horizon: int, *, delta: float = 2.0, jitter: tuple[float, ...] = ()
) -> PlanningSet:
    """Every run of `horizon` consecutive steps of each video, as planning problems.

    o_t is the mean of the feature rows whose second's midpoint lies in [start_t - delta/2, start_t + delta/2), and
    o_{T+1} = o_g the same around the end of step T; windows are clamped to the video and hold at least one row.
    Videos with fewer than `horizon` steps, or whose needed rows are not finite as float32, are skipped and counted.
    jitter: offsets in seconds; each gives a view of every window with every observation's centre shifted by it
    (PlanningSet.views, for training: pipeline.batches draws each observation from a random view).
    """
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    if release.feature_dim is None:
        raise ValueError("build_windows needs a release loaded with features (load_release)")
    index = release.video_index()
    report = LoadReport()
    obs, views, actions, task, video_ids = [], [], [], [], []
    for vid in vids:
        if vid not in index:
            raise KeyError(f"video {vid!r} is not in the release loaded from {release.root}")
        video = release.videos[index[vid]]
        num_windows = len(video.actions) - horizon + 1
        if num_windows < 1:
            report.skip(f"video with fewer than T={horizon} steps", vid)
            continue
        steps_WxT = np.arange(num_windows)[:, None] + np.arange(horizon)
        with np.errstate(over="ignore"):  # float32 before the check: a float64 1e39 is finite, and inf once cast
            windows = [
                np.concatenate([starts[steps_WxT], ends[steps_WxT[:, -1:]]], 1).astype(np.float32)
                for starts, ends in (_step_observations(video, delta, shift) for shift in (0.0, *jitter))
            ]
        if not all(np.isfinite(w).all() for w in windows):
            report.skip("video with non-finite features", vid)
            continue
        obs.append(windows[0])
        if jitter:
            views.append(np.stack(windows[1:], 1))
        actions.append(np.asarray(video.actions, np.int32)[steps_WxT])
        task += [video.task] * num_windows
        video_ids += [index[vid]] * num_windows
    dim = release.feature_dim
    planning_set = PlanningSet(
        obs=np.concatenate(obs) if obs else np.zeros((0, horizon + 1, dim), np.float32),
        views=(np.concatenate(views) if views else np.zeros((0, len(jitter), horizon + 1, dim), np.float32))
        if jitter
        else None,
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


def _step_observations(video: Video, delta: float, shift: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Mean features around each step's start and around each step's end (the centres moved by `shift` seconds):
    two [A, O] arrays."""
    features = np.load(video.features, mmap_mode="r", allow_pickle=False)
    n = video.num_seconds

    def around(centers: np.ndarray) -> np.ndarray:
        return np.stack([features[slice(*window_rows(c, delta, n))].mean(0, dtype=np.float64) for c in centers])

    return around(video.starts + shift), around(video.ends + shift)
