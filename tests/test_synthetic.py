"""The procedural-video world: its structure, its on-disk format, its determinism, and the difficulty it promises."""

import filecmp

import numpy as np
import pytest

from plate_jax import baselines
from plate_jax.data import crosstask, splits, synthetic
from plate_jax.data.windows import build_windows

SMALL = synthetic.WorldConfig(num_tasks=4, num_actions=16, videos_per_task=12, seed=5)
SMALL_FEATURES = synthetic.FeatureConfig(feature_dim=32)


@pytest.fixture(scope="module")
def small_world(tmp_path_factory):
    return synthetic.generate_world(tmp_path_factory.mktemp("w") / "world", SMALL, SMALL_FEATURES)


@pytest.fixture(scope="module")
def default_world(tmp_path_factory):
    root = synthetic.generate_world(tmp_path_factory.mktemp("w") / "default")
    release = crosstask.load_release(root)
    split = splits.make_split(release, "random", seed=0)
    return release, build_windows(release, split.train, 3), build_windows(release, split.test, 3)


def test_world_round_trips_through_the_loader(small_world):
    release = crosstask.load_release(small_world)
    assert len(release.tasks) == 4 and len(release.videos) == 48 and release.feature_dim == 32
    assert set(range(16)) == {a for task in release.tasks for a in task.actions}  # every action is used
    shared = [a for a in range(16) if sum(a in task.actions for task in release.tasks) > 1]
    assert shared, "some steps recur across tasks"
    assert len(release.official_test) == 4 * round(0.15 * 12)
    assert not release.report.skipped


def test_videos_vary_around_the_canonical_order(small_world):
    release = crosstask.load_release(small_world)
    canonical = [v.actions.tolist() == list(release.tasks[v.task].actions) for v in release.videos]
    repeats = [bool((v.actions[1:] == v.actions[:-1]).any()) for v in release.videos]
    gaps = np.concatenate([v.starts[1:] - v.ends[:-1] for v in release.videos])
    assert 0 < sum(canonical) < len(canonical)
    assert any(repeats)
    assert (gaps > 0).any() and (gaps < 0).any()  # idle time between steps, and overlaps
    durations = np.concatenate([v.ends - v.starts for v in release.videos])
    assert durations.min() >= SMALL.min_step_seconds - 0.01 and durations.max() <= SMALL.max_step_seconds + 0.01


def test_lookalike_steps_look_alike_and_others_do_not(small_world):
    release = crosstask.load_release(small_world)
    basis = synthetic.FeatureBasis.draw(release, SMALL_FEATURES)
    pairs = basis.lookalikes
    assert len(pairs) == SMALL_FEATURES.lookalike_pairs
    assert all(any(a in t.actions and b in t.actions for t in release.tasks) for a, b in pairs)
    (a, b), (c, _) = pairs[:2]
    for table in (basis.action_VxO, basis.state_VxO):
        assert np.linalg.norm(table[a] - table[b]) < 0.2 * np.linalg.norm(table[a] - table[c])


def test_generation_is_deterministic(small_world, tmp_path):
    again = synthetic.generate_world(tmp_path / "again", SMALL, SMALL_FEATURES)
    common = [p.relative_to(small_world) for p in small_world.rglob("*") if p.is_file()]
    assert common and len(common) == sum(1 for p in again.rglob("*") if p.is_file())
    _, mismatch, errors = filecmp.cmpfiles(small_world, again, [str(p) for p in common], shallow=False)
    assert not mismatch and not errors
    other = synthetic.generate_world(tmp_path / "other", SMALL, synthetic.FeatureConfig(feature_dim=32, seed=1))
    vid = crosstask.load_release(other).videos[0].vid
    name = f"crosstask_features/{vid}.npy"
    assert not filecmp.cmp(small_world / name, other / name, shallow=False)


def test_generate_world_refuses_to_overwrite(small_world):
    with pytest.raises(FileExistsError, match="already exists"):
        synthetic.generate_world(small_world, SMALL, SMALL_FEATURES)


def test_impossible_world_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="num_actions=500 exceeds"):
        synthetic.generate_world(tmp_path / "w", synthetic.WorldConfig(num_actions=500))
    assert not (tmp_path / "w").exists()


def test_cli_writes_a_world_and_prints_its_report(tmp_path, capsys):
    synthetic.main(["--out", str(tmp_path / "w"), "--num-tasks", "3", "--num-actions", "12", "--videos-per-task",
                    "5", "--features-feature-dim", "16"])  # fmt: skip
    out = capsys.readouterr().out
    assert "3 tasks" in out and "15 annotated videos" in out and "dimension 16" in out and "T=3:" in out


def endpoints(data):
    """concat(o_1, o_g) per problem: [N, 2D]."""
    return data.obs[:, [0, -1]].reshape(len(data), -1)


def success_rate(plans, test):
    return (plans == test.actions).all(1).mean()


def test_default_world_difficulty(default_world):
    """Random is near zero, retrieval on (o_1, o_g) is weak, and the plans are in the observations for a learner."""
    release, train, test = default_world
    rng = np.random.default_rng(0)
    random_sr = success_rate(rng.integers(0, len(release.action_names), test.actions.shape), test)
    retrieval_sr = success_rate(baselines.retrieval_plans(train, test), test)
    # A linear read-out of each action from (o_1, o_g), fitted in closed form: no training loop, but learnable signal.
    x_tr, x_te = endpoints(train).astype(np.float64), endpoints(test).astype(np.float64)
    mean = x_tr.mean(0)
    x_tr, x_te = x_tr - mean, x_te - mean
    gram = x_tr @ x_tr.T + 100.0 * np.eye(len(x_tr))
    targets = np.eye(len(release.action_names))[train.actions]  # [N, T, V]
    coef = np.linalg.solve(gram, targets.reshape(len(x_tr), -1))
    probe = (x_te @ (x_tr.T @ coef)).reshape(len(x_te), 3, -1).argmax(-1)
    probe_sr = success_rate(probe, test)
    assert random_sr < 0.005
    assert 0.005 < retrieval_sr < 0.15
    assert probe_sr > 3 * retrieval_sr


def test_staged_folder_is_published_whole_or_not_at_all(tmp_path):
    with synthetic.staged(tmp_path / "done") as staging:
        (staging / "file").write_text("x")
    assert (tmp_path / "done" / "file").read_text() == "x"
    with pytest.raises(RuntimeError), synthetic.staged(tmp_path / "failed") as staging:
        (staging / "file").write_text("x")
        raise RuntimeError("interrupted")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["done"]  # no partial folder, no staging left behind
