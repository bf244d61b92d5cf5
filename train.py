"""Train and evaluate PlaTe: python train.py --config configs/synthetic_t3.py --workdir DIR [--config.field=value ...]

Re-running on the same workdir resumes from its latest checkpoint; two runs at once on one workdir are refused.
"""

import sys

from absl import app, flags, logging
from ml_collections import config_flags

from plate_jax import distributed
from plate_jax.cli import parse_flags
from plate_jax.data.crosstask import ReleaseFormatError
from plate_jax.training import TrainingDiverged, train_and_evaluate
from plate_jax.workdir import WorkdirBusy

config_flags.DEFINE_config_file("config", None, "a configs/*.py file", lock_config=True)
flags.DEFINE_string("workdir", None, "folder for checkpoints, logs and results")
flags.mark_flags_as_required(["config", "workdir"])


def main(argv):
    del argv
    logging.set_verbosity(logging.WARNING)  # Orbax logs every save at INFO
    distributed.initialize(flags.FLAGS.config)
    try:
        train_and_evaluate(flags.FLAGS.config, flags.FLAGS.workdir)
    except (ValueError, FileNotFoundError, FileExistsError, ReleaseFormatError, TrainingDiverged, WorkdirBusy) as error:
        sys.exit(f"error: {error}")


if __name__ == "__main__":
    app.run(main, flags_parser=parse_flags)
