"""Table I under the protocol of a lineage of published systems, so that a number compares like for like.

A protocol names a split, a vocabulary and a set of metrics (docs/protocols.md gives their formulas):
    plate        the paper's: a random 70/30 split per task, 105 merged step names; SR, accuracy, mIoU per batch
    pdpp         PDPP, KEPP, MTID: PDPP's own 70/30 video lists (data.split = "file"), 105 actions; SR, accuracy,
                 mIoU per batch of 256 ("MIoU1", their headline) and per sample ("MIoU2")
    p3iv_schema  P3IV, SCHEMA, ViterbiPlanNet: the official test list (data.split = "official"), 133 task-specific
                 actions; SR, SCHEMA's accuracy (micro), P3IV's "mAcc" (a macro precision) and the bitwise "mIoU"
                 (acc_iou, per sample then averaged, as SCHEMA's evaluation loop)
The metrics are computed from saved predictions for every planner (point values; the seeds' mean for several).
The split and vocabulary are those the run was trained with: the table says whether they are the lineage's.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from plate_jax import metrics
from plate_jax.evaluation.predictions import Predictions


@dataclasses.dataclass(frozen=True)
class Protocol:
    lineage: str
    split: str  # config.data.split of the lineage
    split_note: str
    vocabulary: str  # config.data.vocabulary of the lineage
    metrics: tuple[tuple[str, Callable[[np.ndarray, np.ndarray], float]], ...]


def _sr(pred, gt):
    return metrics.compute(pred, gt)["sr"]


def _accuracy(pred, gt):
    return metrics.compute(pred, gt)["accuracy"]


def _miou(pred, gt):
    return metrics.compute(pred, gt)["miou"]


def _miou_batch_256(pred, gt):
    return metrics.miou_per_batch(pred, gt, 256)


def _bitwise_per_sample(pred, gt):
    return metrics.legacy_bitwise_miou(pred, gt, batch_size=1)


PROTOCOLS = {
    "plate": Protocol(
        "PlaTe (Sun et al. 2022)",
        "random",
        "a random 70/30 split of each task's videos",
        "merged",
        (
            ("SR %", _sr),
            ("accuracy %", _accuracy),
            ("mIoU % (per batch of 256)", _miou_batch_256),
            ("mIoU % (per sample)", _miou),
        ),
    ),
    "pdpp": Protocol(
        "PDPP, KEPP, MTID",
        "file",
        "PDPP's 70/30 video lists (data.split = file with its lists)",
        "merged",
        (
            ("SR %", _sr),
            ("mAcc % (micro accuracy)", _accuracy),
            ("MIoU1 % (per batch of 256)", _miou_batch_256),
            ("MIoU2 % (per sample)", _miou),
        ),
    ),
    "p3iv_schema": Protocol(
        "P3IV, SCHEMA, ViterbiPlanNet",
        "official",
        "the official test list, videos_val.csv (data.split = official)",
        "task_specific",
        (
            ("SR %", _sr),
            ("Acc % (SCHEMA: micro)", _accuracy),
            ("mAcc % (P3IV: macro precision)", metrics.macro_precision),
            ("mIoU % (bitwise acc_iou, per sample)", _bitwise_per_sample),
        ),
    ),
}


def check(name: str) -> Protocol:
    if name not in PROTOCOLS:
        raise ValueError(f"--protocol must be one of {tuple(PROTOCOLS)}, got {name!r}")
    return PROTOCOLS[name]


def table(saved: Predictions, name: str) -> str:
    """Every planner of the saved predictions under protocol `name`, with a line on whether the run's split and
    vocabulary are the lineage's."""
    protocol, data = check(name), saved.meta["data"]
    if data["source"] == "synthetic":
        note = "A generated world: no published numbers exist for it; only the lineage's metrics apply."
    else:
        same = data["split"] == protocol.split and data["vocabulary"] == protocol.vocabulary
        retrain = f"--config.data.split={protocol.split} --config.data.vocabulary={protocol.vocabulary}"
        verdict = "Like for like." if same else f"Not like for like: retrain with {retrain}."
        note = (
            f"This run: split {data['split']}, vocabulary {data['vocabulary']}. {protocol.lineage}: "
            f"{protocol.split_note}, vocabulary {protocol.vocabulary}. {verdict}"
        )
    heads = [label for label, _ in protocol.metrics]
    lines = [f"Table I under the {name} protocol ({protocol.lineage}). {note}", ""]
    lines += ["| method | " + " | ".join(heads) + " |", "| --- | " + " | ".join("---" for _ in heads) + " |"]
    for method, plans in saved.plans.items():
        values = [np.mean([fn(p, saved.true_actions) for p in np.reshape(plans, (-1, *saved.true_actions.shape))])
                  for _, fn in protocol.metrics]  # fmt: skip
        lines.append(f"| {method} | " + " | ".join(f"{100 * v:.2f}" for v in values) + " |")
    return "\n".join(lines) + "\n"
