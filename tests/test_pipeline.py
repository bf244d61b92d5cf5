"""Batches are a function of (seed, epoch) only, and split exactly across processes and devices."""

import jax
import numpy as np
import pytest

from plate_jax.data import pipeline


def planning_set(n=10, horizon=3, dim=4):
    rng = np.random.default_rng(0)
    return pipeline.PlanningSet(
        obs=rng.standard_normal((n, horizon + 1, dim)).astype(np.float32),
        actions=rng.integers(0, 5, (n, horizon)).astype(np.int32),
        task=np.arange(n, dtype=np.int32) % 2,
        video=np.arange(n, dtype=np.int32),
        action_names=tuple("abcde"),
        task_names=("t0", "t1"),
        video_names=tuple(f"v{i}" for i in range(n)),
    )


def video_order(data, batch_size, **kwargs):
    return np.concatenate([b["video"] for b in pipeline.batches(data, batch_size, **kwargs)])


def test_batches_depend_on_seed_and_epoch_only():
    data = planning_set()
    first = video_order(data, 4, seed=1, epoch=2, drop_remainder=False)
    assert sorted(first) == list(range(10))  # each example once per epoch
    np.testing.assert_array_equal(first, video_order(data, 4, seed=1, epoch=2, drop_remainder=False))
    assert not np.array_equal(first, video_order(data, 4, seed=1, epoch=3, drop_remainder=False))
    assert not np.array_equal(first, video_order(data, 4, seed=2, epoch=2, drop_remainder=False))
    np.testing.assert_array_equal(first, pipeline.epoch_order(10, seed=1, epoch=2))


def test_rows_stay_together_and_remainder_is_optional():
    data = planning_set()
    dropped = list(pipeline.batches(data, 4, seed=0, epoch=0))
    kept = list(pipeline.batches(data, 4, seed=0, epoch=0, drop_remainder=False))
    assert [len(b["video"]) for b in dropped] == [4, 4] and [len(b["video"]) for b in kept] == [4, 4, 2]
    for batch in kept:
        np.testing.assert_array_equal(batch["obs"], data.obs[batch["video"]])
        np.testing.assert_array_equal(batch["actions"], data.actions[batch["video"]])
        np.testing.assert_array_equal(batch["task"], batch["video"] % 2)
    unshuffled = video_order(data, 3, seed=0, epoch=0, shuffle=False, drop_remainder=False)
    np.testing.assert_array_equal(unshuffled, np.arange(10))


def test_process_shares_reassemble_the_global_batch():
    data = planning_set(n=12)
    whole = list(pipeline.batches(data, 6, seed=0, epoch=1))
    shares = [list(pipeline.batches(data, 6, seed=0, epoch=1, process_index=p, process_count=3)) for p in range(3)]
    for i, batch in enumerate(whole):
        for key in batch:
            np.testing.assert_array_equal(np.concatenate([s[i][key] for s in shares]), batch[key])
    with pytest.raises(ValueError, match="global batch of 6 does not split evenly over 4 processes"):
        next(pipeline.batches(data, 6, seed=0, epoch=0, process_count=4))


def test_device_split_matches_local_devices():
    assert jax.local_device_count() == 2  # tests/conftest.py
    batch = next(pipeline.batches(planning_set(), 6, seed=0, epoch=0))
    split = pipeline.device_split(batch, jax.local_device_count())
    assert split["obs"].shape == (2, 3, 4, 4) and split["actions"].shape == (2, 3, 3)
    np.testing.assert_array_equal(split["video"].reshape(-1), batch["video"])
    with pytest.raises(ValueError, match="batch of 6 does not split evenly over 4 devices"):
        pipeline.device_split(batch, 4)


def test_planning_set_checks_shapes_and_actions():
    data = planning_set()
    with pytest.raises(ValueError, match=r"PlanningSet.obs has leading shape \(10, 3\), expected \(10, 4\)"):
        pipeline.PlanningSet(**{**vars(data), "obs": data.obs[:, :3]})
    with pytest.raises(ValueError, match=r"actions must lie in \[0, 5\)"):
        pipeline.PlanningSet(**{**vars(data), "actions": data.actions + 5})
    assert len(data.subset(data.task == 1)) == 5 and data.subset(np.array([2])).video.tolist() == [2]


def test_jittered_views_are_drawn_per_observation_as_a_function_of_seed_and_epoch():
    data = planning_set(n=12)
    views = np.stack([data.obs + 100, data.obs + 200], 1)  # view j adds 100 j: the draw is readable
    jittered = pipeline.PlanningSet(**{**data.__dict__, "views": views})
    first = list(pipeline.batches(jittered, 4, seed=3, epoch=1))
    again = list(pipeline.batches(jittered, 4, seed=3, epoch=1))
    plain = list(pipeline.batches(data, 4, seed=3, epoch=1))
    drawn = np.concatenate([(b["obs"] - p["obs"]).mean(-1) for b, p in zip(first, plain, strict=True)])
    np.testing.assert_allclose(drawn, np.round(drawn / 100) * 100, atol=1e-4)  # each slot: one whole view
    assert set(np.round(drawn / 100).astype(int).ravel().tolist()) == {0, 1, 2}
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a["obs"], b["obs"])
    other = np.concatenate([b["obs"] for b in pipeline.batches(jittered, 4, seed=3, epoch=2)])
    assert not np.array_equal(np.sort(other, 0), np.sort(np.concatenate([b["obs"] for b in first]), 0))
    assert jittered.subset(np.arange(3)).views.shape == (3, 2, 4, 4)
