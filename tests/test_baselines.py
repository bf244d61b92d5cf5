"""The feature-free baselines on hand-built planning sets with known answers."""

import numpy as np

from plate_jax import baselines
from plate_jax.data.pipeline import PlanningSet


def planning_set(obs_NxT1xD, actions_NxT, task_N):
    actions_NxT = np.asarray(actions_NxT, np.int32)
    n = len(actions_NxT)
    return PlanningSet(
        obs=np.asarray(obs_NxT1xD, np.float32),
        actions=actions_NxT,
        task=np.asarray(task_N, np.int32),
        video=np.arange(n, dtype=np.int32),
        action_names=tuple(f"a{i}" for i in range(6)),
        task_names=("t0", "t1", "t2"),
        video_names=tuple(f"v{i}" for i in range(n)),
    )


def endpoints_set(points, actions, task):
    """Windows whose o_1 and o_g are the given 2-d points; the middle observation is noise the retrieval ignores."""
    obs = [[start, [100.0, -100.0], goal] for start, goal in points]
    return planning_set(obs, actions, task)


def test_retrieval_returns_the_plan_of_the_nearest_training_window_on_start_and_goal():
    train = endpoints_set([([0, 0], [1, 1]), ([5, 5], [6, 6]), ([0, 0], [9, 9])], [[1, 2], [3, 4], [5, 0]], [0, 1, 2])
    test = endpoints_set([([5.2, 4.9], [6, 6.1]), ([0, 0.1], [8, 9]), ([0.1, 0], [1, 1.2])], [[0, 0]] * 3, [0] * 3)
    np.testing.assert_array_equal(baselines.retrieval_plans(train, test, chunk=2), [[3, 4], [5, 0], [1, 2]])


def test_most_frequent_plan_overall_and_per_task_with_a_fallback():
    obs = np.zeros((5, 3, 1))
    train = planning_set(obs, [[1, 2], [3, 4], [3, 4], [1, 2], [1, 2]], [0, 1, 1, 0, 1])
    test = planning_set(obs[:3], [[0, 0]] * 3, [1, 0, 2])
    np.testing.assert_array_equal(baselines.most_frequent_plans(train, test), [[1, 2]] * 3)
    # task 1's plans: (3, 4) twice, (1, 2) once; task 2 has no training plans: the overall (1, 2)
    np.testing.assert_array_equal(baselines.most_frequent_plans(train, test, by_task=True), [[3, 4], [1, 2], [1, 2]])


def test_random_plans_cover_the_vocabulary_and_follow_the_seed():
    train = planning_set(np.zeros((1, 4, 1)), [[0, 1, 2]], [0])
    test = planning_set(np.zeros((2000, 4, 1)), np.zeros((2000, 3)), np.zeros(2000))
    plans = baselines.random_plans(train, test, seed=1)
    assert plans.shape == (2000, 3) and set(np.unique(plans).tolist()) == set(range(6))
    np.testing.assert_array_equal(plans, baselines.random_plans(train, test, seed=1))
    assert not np.array_equal(plans, baselines.random_plans(train, test, seed=2))
