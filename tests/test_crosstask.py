"""The CrossTask loader on a hand-written release with the real release's quirks, with windows computed by hand."""

import json

import numpy as np
import pytest

from plate_jax.data import crosstask, splits
from plate_jax.data.crosstask import ReleaseFormatError
from plate_jax.data.windows import build_windows, window_rows

TASKS = """111
Make tea
http://example.com/tea
3
boil water,pour water,add tea

222
Make coffee
http://example.com/coffee
4
boil water,grind beans,pour water,add milk
"""
# merged vocabulary: boil water 0, pour water 1, add tea 2, grind beans 3, add milk 4
ANNOTATIONS = {
    # unsorted lines, step 2 overlaps step 1, and a segment that starts past the 15 feature rows
    "111_vidA": "3,10.0,12.0\n1,0.5,3.0\n2,2.5,6.0\n2,20.0,22.0\n",
    # a repeated step
    "111_vidB": "1,1.0,2.0\n1,3.0,4.0\n2,5.0,7.0\n3,8.0,9.5\n",
    # the last step runs past the 10 feature rows, so its end is clamped
    "222_vidC": "1,0.0,1.0\n2,2.0,3.0\n\n3,4.0,5.0\n4,6.0,14.0\n",
    "222_vidF": "1,0,1\n2,2,3\n",  # no feature file
    "111_vidG": "1,1.0,2.0\n",  # one step: fewer than T
    "222_vidH": "1,0,1\n2,2,3\n3,4,5\n",  # non-finite features
    "222_vidI": "1,0,1\n2,2,3\n3,4,5\n",  # truncated feature file
    "111_vidJ": "1,0,1\n",  # annotated but not listed in videos.csv
}
VIDEOS = [
    "111,vidA,u", "111,vidB,u", "222,vidC,u", "222,vidD,u", "333,vidE,u", "222,vidF,u", "111,vidG,u", "222,vidH,u",
    "222,vidI,u",
]  # fmt: skip
NUM_SECONDS = {"vidA": 15, "vidB": 12, "vidC": 10, "vidG": 5, "vidH": 8, "vidI": 8}


def features(vid: str, num_seconds: int) -> np.ndarray:
    """Row r is [r, r^2, code(vid)]: window means are easy to compute by hand."""
    rows = np.arange(num_seconds, dtype=np.float32)
    return np.stack([rows, rows**2, np.full_like(rows, ord(vid[-1]))], 1)


def write_release(root, tasks=TASKS, annotations=ANNOTATIONS, videos=VIDEOS):
    rdir = root / "crosstask_release"
    (rdir / "annotations").mkdir(parents=True)
    (rdir / "tasks_primary.txt").write_text(tasks)
    (rdir / "videos.csv").write_text("\n".join(videos) + "\n")
    (rdir / "videos_val.csv").write_text("222,vidC,u\n")
    for key, text in annotations.items():
        (rdir / "annotations" / f"{key}.csv").write_text(text)
    fdir = root / "crosstask_features"
    fdir.mkdir()
    for vid, n in NUM_SECONDS.items():
        array = features(vid, n)
        if vid == "vidH":
            array[3, 1] = np.nan
        np.save(fdir / f"{vid}.npy", array)
    path = fdir / "vidI.npy"
    path.write_bytes(path.read_bytes()[:-7])
    return root


@pytest.fixture
def release(tmp_path):
    return crosstask.load_release(write_release(tmp_path))


def test_tasks_and_vocabularies(tmp_path):
    write_release(tmp_path)
    merged = crosstask.read_annotations(tmp_path)
    assert merged.action_names == ("boil water", "pour water", "add tea", "grind beans", "add milk")
    assert [t.actions for t in merged.tasks] == [(0, 1, 2), (0, 3, 1, 4)]
    specific = crosstask.read_annotations(tmp_path, vocabulary="task_specific")
    assert len(specific.action_names) == 7
    assert specific.tasks[1].actions == (3, 4, 5, 6)
    assert specific.action_names[0] == "boil water (Make tea)"
    assert specific.action_names[3] == "boil water (Make coffee)"


def test_annotations_sorted_with_overlaps_and_repeats_kept(release):
    videos = {v.vid: v for v in release.videos}
    a = videos["vidA"]
    np.testing.assert_array_equal(a.actions, [0, 1, 2])  # sorted by start; the past-the-end segment dropped
    np.testing.assert_array_equal(a.starts, [0.5, 2.5, 10.0])
    np.testing.assert_array_equal(a.ends, [3.0, 6.0, 12.0])  # step 2 starts before step 1 ends: kept as is
    np.testing.assert_array_equal(videos["vidB"].actions, [0, 0, 1, 2])  # the repeat is a step of its own
    np.testing.assert_array_equal(videos["vidC"].actions, [0, 3, 1, 4])
    assert videos["vidC"].ends[-1] == 10.0  # clamped to the 10 feature rows
    assert videos["vidA"].num_seconds == 15 and release.feature_dim == 3


def test_load_report_counts_and_names_each_skip(release):
    report = release.report
    assert report.skipped["video without annotations"] == ["222_vidD"]
    assert report.skipped["video of a task not in tasks_primary.txt"] == ["333_vidE"]
    assert report.skipped["video without features"] == ["vidF"]
    assert report.skipped["unreadable feature file"] == ["vidI"]
    assert report.skipped["segment past the end of the video"] == ["vidA segment 4"]
    assert report.skipped["annotation file of a video not in videos.csv"] == ["111_vidJ"]
    assert sorted(v.vid for v in release.videos) == ["vidA", "vidB", "vidC", "vidG", "vidH"]
    assert "skipped      1  video without features  (vidF)" in str(report)


def test_window_rows_by_hand():
    assert window_rows(2.5, 2.0, 15) == (1, 3)  # midpoints 1.5, 2.5 lie in [1.5, 3.5)
    assert window_rows(0.5, 2.0, 15) == (0, 1)  # clamped at the start
    assert window_rows(10.0, 2.0, 10) == (9, 10)  # clamped at the end, still one row
    assert window_rows(14.0, 2.0, 10) == (9, 10)
    assert window_rows(3.0, 4.0, 15) == (1, 5)


def test_windows_by_hand(release):
    windows = build_windows(release, ["vidA", "vidB", "vidC", "vidG", "vidH"], horizon=2)
    mean = lambda vid, rows: features(vid, NUM_SECONDS[vid])[rows].mean(0)  # noqa: E731
    # vidA: starts 0.5, 2.5, 10 -> rows {0}, {1,2}, {9,10}; ends 3, 6, 12 -> rows {2,3}, {5,6}, {11,12}
    expected_a = [
        [mean("vidA", [0]), mean("vidA", [1, 2]), mean("vidA", [5, 6])],
        [mean("vidA", [1, 2]), mean("vidA", [9, 10]), mean("vidA", [11, 12])],
    ]
    np.testing.assert_allclose(windows.obs[:2], expected_a)
    np.testing.assert_array_equal(windows.actions[:5], [[0, 1], [1, 2], [0, 0], [0, 1], [1, 2]])
    # vidC's last window ends at the clamped 10 s: the goal is the last row alone
    np.testing.assert_allclose(windows.obs[7, -1], mean("vidC", [9]))
    assert len(windows) == 2 + 3 + 3
    index = release.video_index()
    np.testing.assert_array_equal(windows.video, [index["vidA"]] * 2 + [index["vidB"]] * 3 + [index["vidC"]] * 3)
    np.testing.assert_array_equal(windows.task, [0] * 5 + [1] * 3)
    assert windows.obs.dtype == np.float32 and windows.actions.dtype == np.int32
    assert windows.report.skipped == {
        "video with fewer than T=2 steps": ["vidG"],
        "video with non-finite features": ["vidH"],
    }
    assert windows.task_names == ("Make tea", "Make coffee")


def test_windows_at_longer_horizon_skip_short_videos(release):
    windows = build_windows(release, ["vidA", "vidB", "vidC"], horizon=4)
    assert len(windows) == 2  # vidB and vidC have 4 steps; vidA has 3
    assert windows.report.count("video with fewer than T=4 steps") == 1


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda f: f["tasks"].replace("\n4\n", "\n5\n"), r"tasks_primary.txt:11: card says 5 steps but lists 4"),
        (lambda f: f["tasks"].replace("\n3\n", "\nthree\n"), r"tasks_primary.txt:4: step count must be a number"),
        (lambda f: f["tasks"].replace("pour water,add tea", "pour water,,add tea"), r"tasks_primary.txt:5: empty step"),
        (lambda f: {**f["annotations"], "111_vidB": "1,1,2\n4,3,4\n"}, r"111_vidB.csv:2: step 4 is outside"),
        (lambda f: {**f["annotations"], "111_vidB": "1,1,2\n\n2,3\n"}, r"111_vidB.csv:3: expected step,start,end"),
        (lambda f: {**f["annotations"], "111_vidB": "1,one,2\n"}, r"111_vidB.csv:1: expected step,start,end"),
        (lambda f: {**f["annotations"], "111_vidB": "1,5,2\n"}, r"111_vidB.csv:1: expected 0 <= start <= end"),
        (lambda f: [*f["videos"][:2], "111;vidX", *f["videos"][2:]], r"videos.csv:3: expected task,vid,url"),
    ],
)
def test_malformed_input_names_file_and_line(tmp_path, mutate, message):
    files = {"tasks": TASKS, "annotations": ANNOTATIONS, "videos": VIDEOS}
    changed = mutate(files)
    key = "tasks" if isinstance(changed, str) else "annotations" if isinstance(changed, dict) else "videos"
    write_release(tmp_path, **{**files, key: changed})
    with pytest.raises(ReleaseFormatError, match=message):
        crosstask.load_release(tmp_path)


def test_feature_file_with_python_objects_is_rejected(tmp_path):
    write_release(tmp_path)
    np.save(tmp_path / "crosstask_features" / "vidB.npy", np.array([[{"x": 1}]], dtype=object), allow_pickle=True)
    with pytest.raises(ReleaseFormatError, match=r"vidB.npy: holds Python objects"):
        crosstask.load_release(tmp_path)


@pytest.mark.parametrize("odd", ["vidA", "vidB"])  # vidA is listed first: the majority's width still wins
def test_feature_width_mismatch_names_the_odd_file_out(tmp_path, odd):
    write_release(tmp_path)
    np.save(tmp_path / "crosstask_features" / f"{odd}.npy", np.zeros((12, 5), np.float32))
    with pytest.raises(ReleaseFormatError, match=rf"1 feature files have a width other than the 3 .*{odd}.npy \(5\)$"):
        crosstask.load_release(tmp_path)


def test_missing_release_and_features_are_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="no CrossTask release under"):
        crosstask.load_release(tmp_path)
    write_release(tmp_path)
    with pytest.raises(FileNotFoundError, match=r"features directory .*nowhere does not exist"):
        crosstask.load_release(tmp_path, features_dir=tmp_path / "nowhere")


def test_empty_annotations_or_features_folders_are_clear_errors_with_the_report(tmp_path):
    write_release(tmp_path)
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match=r"(?s)no video of .* has a readable feature file in .*empty.*"
                       r"skipped +7 +video without features"):  # fmt: skip
        crosstask.load_release(tmp_path, features_dir=tmp_path / "empty")
    for path in (tmp_path / "crosstask_release" / "annotations").iterdir():
        path.unlink()
    with pytest.raises(FileNotFoundError, match=r"(?s)no annotated video in .*annotations.*video without annotations"):
        crosstask.load_release(tmp_path)


def test_float64_features_that_overflow_float32_are_skipped(tmp_path):
    write_release(tmp_path)
    np.save(tmp_path / "crosstask_features" / "vidB.npy", np.full((12, 3), 1e39))  # finite in float64 only
    release = crosstask.load_release(tmp_path)
    windows = build_windows(release, ["vidA", "vidB"], horizon=2)
    assert windows.report.skipped["video with non-finite features"] == ["vidB"]
    assert np.isfinite(windows.obs).all() and set(windows.video.tolist()) == {release.video_index()["vidA"]}


def test_release_dir_itself_is_accepted_as_root(tmp_path):
    write_release(tmp_path)
    release = crosstask.load_release(tmp_path / "crosstask_release", features_dir=tmp_path / "crosstask_features")
    assert len(release.videos) == 5


def test_splits_are_disjoint_and_deterministic(release):
    official = splits.make_split(release, "official", val_fraction=0.0)
    assert official.test == ("vidC",) and set(official.train) == {"vidA", "vidB", "vidG", "vidH"}
    one = splits.make_split(release, "random", seed=3, test_fraction=0.5, val_fraction=0.4)
    assert one == splits.make_split(release, "random", seed=3, test_fraction=0.5, val_fraction=0.4)
    assert set(one.train) | set(one.val) | set(one.test) == {v.vid for v in release.videos}
    # drawn over the annotated videos, features or not: Make tea has vidA, vidB, vidG -> round(1.5) = 2 test
    assert dict(release.annotated) == {"vidA": 0, "vidB": 0, "vidC": 1, "vidF": 1, "vidG": 0, "vidH": 1, "vidI": 1}
    assert sum(dict(release.annotated)[v] == 0 for v in one.test) == 2
    with pytest.raises(AssertionError, match="videos in both train and test"):
        splits.Split(("vidA", "vidB"), (), ("vidB",))


@pytest.mark.parametrize("seed", range(4))
def test_a_missing_feature_file_moves_no_other_video_between_splits(tmp_path, seed):
    write_release(tmp_path)
    full = splits.make_split(crosstask.load_release(tmp_path), seed=seed, test_fraction=0.4, val_fraction=0.4)
    (tmp_path / "crosstask_features" / "vidB.npy").unlink()
    fewer = splits.make_split(crosstask.load_release(tmp_path), seed=seed, test_fraction=0.4, val_fraction=0.4)
    for part in ("train", "val", "test"):
        assert getattr(fewer, part) == tuple(v for v in getattr(full, part) if v != "vidB")


def test_split_files_in_both_published_formats(release, tmp_path):
    (tmp_path / "test.json").write_text(json.dumps([{"vid": "vidC", "task": "222"}, {"vid": "vidZ", "task": "1"}]))
    (tmp_path / "train.csv").write_text("111,vidA\n111,vidB\n")
    split = splits.make_split(
        release, "file", test_file=tmp_path / "test.json", train_file=tmp_path / "train.csv", val_fraction=0.0
    )
    assert split.test == ("vidC",) and split.train == ("vidA", "vidB")
    assert split.report.skipped["test.json entry not in the loaded release"] == ["vidZ"]
    assert split.report.skipped["video in neither split file"] == ["vidG", "vidH"]
    (tmp_path / "bad.csv").write_text("111,vidA\n111\n")
    with pytest.raises(ReleaseFormatError, match=r"bad.csv:2: expected task,vid"):
        splits.make_split(release, "file", test_file=tmp_path / "bad.csv")


def test_jittered_views_shift_every_observation_by_whole_seconds(release):
    windows = build_windows(release, ["vidA"], horizon=2, jitter=(-1.0, 1.0))
    mean = lambda rows: features("vidA", 15)[rows].mean(0)  # noqa: E731
    assert windows.views.shape == (2, 2, 3, 3)
    # window 0: starts 0.5, 2.5 and the end 6 of step 2, shifted by -1 s and +1 s (clamped at the start)
    np.testing.assert_allclose(windows.views[0, 0], [mean([0]), mean([0, 1]), mean([4, 5])])
    np.testing.assert_allclose(windows.views[0, 1], [mean([0, 1]), mean([2, 3]), mean([6, 7])])
    assert build_windows(release, ["vidA"], horizon=2).views is None
