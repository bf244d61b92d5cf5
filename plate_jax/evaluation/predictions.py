"""Every planner's test plans, saved beside results.json so that the metrics can be recomputed from them alone.

WORKDIR/predictions.npz (predictions_latest.npz, predictions_stepN.npz for other checkpoints; numpy arrays only,
read with allow_pickle=False):
    window [N]            the test window's index (the order of the test split)
    video [N], video_name [N]   its video, as an index and by name
    true_actions [N, T], true_task [N]
    plan_000, plan_001 ...  each planner's plans, [N, T] or [S, N, T] for S seeds, named in meta["planners"]
    beam_actions [N, K, T], beam_log_prob [N, K]   PlaTe's K beams at the largest beam size (the seeds' ensemble's
                          with several) and their log-probabilities; true_log_prob [N] the true plan's
    task_log_probs [N, C], predicted_task [N]   the task classifier's (when the world has several tasks)
    meta                  JSON: the planners' names, the paired comparisons, the metric settings, and what was chosen
                          on validation (copied into results.json, not recomputed: validation plans are not saved)
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np

from plate_jax.data.pipeline import PlanningSet

FORMAT = 1


@dataclasses.dataclass(frozen=True)
class Predictions:
    true_actions: np.ndarray  # [N, T]
    video: np.ndarray  # [N] int: the bootstrap's groups
    video_name: np.ndarray  # [N] str
    true_task: np.ndarray  # [N] int
    plans: dict[str, np.ndarray]  # planner -> [N, T] or [S, N, T]
    arrays: dict[str, np.ndarray]  # beam_actions, beam_log_prob, true_log_prob, task_log_probs, predicted_task
    meta: dict

    @classmethod
    def of_test(cls, test: PlanningSet, plans: dict, arrays: dict, meta: dict) -> Predictions:
        names = np.array(test.video_names)[test.video]
        return cls(test.actions, test.video, names, test.task, plans, arrays, meta)


def write(path: Path, predictions: Predictions) -> None:
    """predictions.npz, through a temporary file renamed into place."""
    p = predictions
    meta = {**p.meta, "format": FORMAT, "planners": list(p.plans)}
    arrays = {
        "window": np.arange(len(p.true_actions)),
        "video": p.video,
        "video_name": np.asarray(p.video_name, str),
        "true_actions": p.true_actions,
        "true_task": p.true_task,
        **{f"plan_{i:03d}": np.asarray(plans) for i, plans in enumerate(p.plans.values())},
        **{key: np.asarray(value) for key, value in p.arrays.items()},
        "meta": np.array(json.dumps(meta)),
    }
    temporary = path.with_name(f".{path.name}.tmp.npz")
    np.savez_compressed(temporary, **arrays)
    os.replace(temporary, path)


def read(path: Path) -> Predictions:
    """The predictions of `path`; a clear error for a missing file or another format."""
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: evaluate the run first (python evaluate.py --config ... --workdir)")
    with np.load(path, allow_pickle=False) as saved:
        arrays = {key: saved[key] for key in saved.files}
    meta = json.loads(str(arrays.pop("meta")))
    if meta.get("format") != FORMAT:
        raise ValueError(f"{path} has format {meta.get('format')}; this plate_jax reads format {FORMAT}")
    plans = {name: arrays.pop(f"plan_{i:03d}") for i, name in enumerate(meta["planners"])}
    head = [arrays.pop(key) for key in ("true_actions", "video", "video_name", "true_task")]
    arrays.pop("window")
    return Predictions(*head, plans, arrays, meta)
