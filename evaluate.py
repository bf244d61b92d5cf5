"""Evaluate a trained run: python evaluate.py --config CONFIG --workdir DIR [--checkpoint best|latest|STEP]

Plans the test split with PlaTe (several beam sizes, the discrepancy constraint, a transition prior) and every
baseline, and writes DIR/results.json, DIR/results.md (printed) and, with matplotlib, DIR/figures/.
"""

import sys

from absl import app, flags, logging
from ml_collections import config_flags

from plate_jax.cli import parse_flags
from plate_jax.data.crosstask import ReleaseFormatError
from plate_jax.evaluation import evaluate
from plate_jax.training import TrainingDiverged
from plate_jax.workdir import WorkdirBusy

config_flags.DEFINE_config_file("config", None, "the configs/*.py file the run was trained with", lock_config=True)
flags.DEFINE_string("workdir", None, "the training run's folder")
flags.DEFINE_string("checkpoint", "best", "best (highest validation SR), latest, or a step number")
flags.mark_flags_as_required(["config", "workdir"])


def main(argv):
    del argv
    logging.set_verbosity(logging.WARNING)
    checkpoint = flags.FLAGS.checkpoint
    if checkpoint not in ("best", "latest") and not checkpoint.isdigit():
        sys.exit(f"error: --checkpoint must be best, latest or a step number, got {checkpoint!r}")
    try:
        evaluate(flags.FLAGS.config, flags.FLAGS.workdir, int(checkpoint) if checkpoint.isdigit() else checkpoint)
    except (ValueError, FileNotFoundError, ReleaseFormatError, TrainingDiverged, WorkdirBusy) as error:
        sys.exit(f"error: {error}")


if __name__ == "__main__":
    app.run(main, flags_parser=parse_flags)
