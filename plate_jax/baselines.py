"""The baselines for Table I that need no training loop: random, retrieval and the most frequent training T-gram.

Each maps (train, test) PlanningSets to plans [N_test, T]. The learned baseline, DDN, is a model (models.ddn).
"""

from __future__ import annotations

import collections

import numpy as np

from plate_jax.data.pipeline import PlanningSet


def random_plans(train: PlanningSet, test: PlanningSet, *, seed: int = 0) -> np.ndarray:
    """Uniform over the vocabulary at every step."""
    return np.random.default_rng(seed).integers(0, train.num_actions, test.actions.shape).astype(np.int32)


def retrieval_plans(train: PlanningSet, test: PlanningSet, *, chunk: int = 1024) -> np.ndarray:
    """The plan of the training window nearest (L2) on concat(o_1, o_g): DDN's retrieval baseline "RB"."""

    def endpoints(windows: PlanningSet) -> np.ndarray:
        return windows.obs[:, [0, -1]].reshape(len(windows), -1).astype(np.float32)

    x_train = endpoints(train)
    norms_train = (x_train.astype(np.float64) ** 2).sum(1)
    nearest = []
    for start in range(0, len(test), chunk):
        x = endpoints(test.subset(np.arange(start, min(start + chunk, len(test)))))
        nearest.append((norms_train[None] - 2.0 * (x @ x_train.T)).argmin(1))  # |x|^2 is the same for every row
    return train.actions[np.concatenate(nearest)]


def most_frequent_plans(train: PlanningSet, test: PlanningSet, *, by_task: bool = False) -> np.ndarray:
    """The most frequent training plan (ties: the first seen); by_task: of the test sample's true task (an oracle:
    the planners never see the task), falling back to the overall one for a task without training plans."""

    def most_common(rows: np.ndarray) -> np.ndarray:
        return np.asarray(collections.Counter(map(tuple, rows.tolist())).most_common(1)[0][0], np.int32)

    overall = most_common(train.actions)
    if not by_task:
        return np.tile(overall, (len(test), 1))
    per_task = {task: most_common(train.actions[train.task == task]) for task in np.unique(train.task)}
    return np.stack([per_task.get(task, overall) for task in test.task.tolist()])
