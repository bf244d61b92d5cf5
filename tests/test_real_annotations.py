"""The real CrossTask annotations (../shared) through the loader, the published splits, and generated features."""

import numpy as np
import pytest

from plate_jax.data import crosstask, splits, synthetic
from plate_jax.data.windows import build_windows


@pytest.fixture(scope="module")
def annotations(shared):
    return crosstask.read_annotations(shared)


def test_release_structure(annotations, shared):
    assert len(annotations.tasks) == 18
    assert sum(len(t.steps) for t in annotations.tasks) == 133
    assert len(annotations.action_names) == 105
    assert len(annotations.videos) == 2750
    assert len(annotations.official_test) == 360
    assert len(crosstask.read_annotations(shared, vocabulary="task_specific").action_names) == 133
    # videos.csv also lists related (non-primary) tasks' videos: counted, not loaded
    assert annotations.report.count("video of a task not in tasks_primary.txt") == 4700 - 2750
    assert annotations.report.count("video without annotations") == 0


def test_real_quirks_are_present_and_kept(annotations):
    lengths = np.array([len(v.actions) for v in annotations.videos])
    assert (lengths < 3).sum() == 58 + 126  # videos with 1 or 2 steps: no T=3 window
    overlapping = sum(bool((v.starts[1:] < v.ends[:-1]).any()) for v in annotations.videos)
    repeating = sum(len(set(v.actions.tolist())) < len(v.actions) for v in annotations.videos)
    assert overlapping == 744 and repeating == 1799
    assert all((np.diff(v.starts) >= 0).all() for v in annotations.videos)


def test_published_splits(annotations, shared):
    folder = shared / "crosstask_splits"
    pdpp = splits.make_split(
        annotations, "file", train_file=folder / "pdpp_train_list.json", test_file=folder / "pdpp_test_list.json"
    )
    assert len(pdpp.train) + len(pdpp.val) == 1943 and len(pdpp.test) == 805
    assert pdpp.report.count("video in neither split file") == 2750 - 1943 - 805
    plate = splits.make_split(
        annotations, "file", train_file=folder / "plate_train.csv", test_file=folder / "plate_test.csv"
    )
    assert len(plate.train) + len(plate.val) == 2200 and len(plate.test) == 340
    assert set(plate.test) <= annotations.official_test
    official = splits.make_split(annotations, "official")
    assert len(official.test) == 360 and len(official.train) + len(official.val) == 2390
    paper = splits.make_split(annotations, "random", seed=0)
    assert len(paper.test) == sum(round(0.3 * sum(v.task == t for v in annotations.videos)) for t in range(18))


def test_generated_features_for_real_annotations(shared, tmp_path):
    config = synthetic.FeatureConfig(feature_dim=8)
    synthetic.synthesize_features(shared, tmp_path, config)
    release = crosstask.load_release(shared, features_dir=tmp_path)
    assert len(release.videos) == 2750 and release.feature_dim == 8
    assert release.report.count("segment past the end of the video") == 0  # features cover every annotation
    annotations = {v.vid: v for v in crosstask.read_annotations(shared).videos}
    vids = [v.vid for v in release.videos]
    windows = build_windows(release, vids, horizon=3)
    assert len(windows) == sum(max(len(annotations[v].actions) - 2, 0) for v in vids)
    assert windows.report.count("video with fewer than T=3 steps") == 58 + 126
    first = release.videos[windows.video[0]]
    np.testing.assert_array_equal(windows.actions[0], annotations[first.vid].actions[:3])
