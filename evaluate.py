"""Evaluate a trained run: python evaluate.py --config CONFIG --workdir DIR [--checkpoint best|latest|STEP]
[--protocol plate|pdpp|p3iv_schema]; or recompute its metrics: python evaluate.py --rescore DIR [--protocol ...]

Plans the test split with PlaTe (several beam sizes, the discrepancy constraint, a transition prior, task-aware
search) and every baseline, and writes DIR/results.json, DIR/results.md (printed), DIR/predictions.npz (every
planner's test plans) and, with matplotlib, DIR/figures/. --rescore recomputes every metric from predictions.npz
alone and checks it against results.json.
"""

import sys

from absl import app, flags, logging
from ml_collections import config_flags

from plate_jax.cli import parse_flags
from plate_jax.data.crosstask import ReleaseFormatError
from plate_jax.evaluation import evaluate, rescore
from plate_jax.training import TrainingDiverged
from plate_jax.workdir import WorkdirBusy

config_flags.DEFINE_config_file("config", None, "the configs/*.py file the run was trained with", lock_config=True)
flags.DEFINE_string("workdir", None, "the training run's folder")
flags.DEFINE_string("checkpoint", "best", "best (highest validation SR), latest, or a step number")
flags.DEFINE_string("protocol", "plate", "the lineage whose split, vocabulary and metrics Table I is shown under")
flags.DEFINE_string("rescore", None, "a workdir: recompute its metrics from predictions.npz alone (no --config)")


def main(argv):
    del argv
    logging.set_verbosity(logging.WARNING)
    checkpoint = flags.FLAGS.checkpoint
    if checkpoint not in ("best", "latest") and not checkpoint.isdigit():
        sys.exit(f"error: --checkpoint must be best, latest or a step number, got {checkpoint!r}")
    checkpoint = int(checkpoint) if checkpoint.isdigit() else checkpoint
    f = flags.FLAGS
    if f.rescore is None and (f.config is None or f.workdir is None):
        sys.exit("error: give --config and --workdir (evaluate a run), or --rescore DIR (recompute its metrics)")
    try:
        if f.rescore is not None:
            rescore(f.rescore, checkpoint, f.protocol)
        else:
            evaluate(f.config, f.workdir, checkpoint, f.protocol)
    except (ValueError, FileNotFoundError, ReleaseFormatError, TrainingDiverged, WorkdirBusy) as error:
        sys.exit(f"error: {error}")


if __name__ == "__main__":
    app.run(main, flags_parser=parse_flags)
