"""Seeds trained as separate runs, evaluated as one run of S seeds is (a run trained with train.num_seeds = S):
each seed's rows, the seeds' mean with its Student-t interval across seeds, and their ensemble (the seeds' action
log-probabilities averaged inside the beam search, one plan per trajectory), PlaTe and each run's DDN on one set
of episodes, images and noise (the first run's config.seed draws them; evaluate.py on each run drew its own).

    python -m experiments.seed_ensemble --out OUT --runs WORKDIR ...

Each run holds one seed, config.seed s, s + 1, ... in the order given, trained with the first run's config but for
its seed (its eval block is the one used) on the same split, and plans with its best checkpoint. Writes Table I or
II into OUT as evaluate.py writes it into a workdir (results.json, results.md, figures/ and for Table I
predictions.npz).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ml_collections import ConfigDict

from plate_jax.data import load_datasets
from plate_jax.evaluation import check_eval, restore, trained, trained_ddn, write_table
from plate_jax.models import Trained, make_model
from plate_jax.workdir import RESUMABLE, check_split, differences, recorded_config


def check_runs(workdirs: list[Path]) -> list:
    """Each run's recorded config, or a ValueError naming the run that holds several seeds, another config or a
    seed out of order."""
    configs = [recorded_config(workdir) for workdir in workdirs]
    first = configs[0]
    for i, (workdir, config) in enumerate(zip(workdirs, configs, strict=True)):
        if config.train.num_seeds != 1:
            raise ValueError(f"{workdir} holds {config.train.num_seeds} seeds (train.num_seeds); give runs of one")
        if config.seed != first.seed + i:
            raise ValueError(f"{workdir} has config.seed {config.seed}; run {i} of the list must be seed "
                             f"{first.seed + i} (the first run's seed + {i})")  # fmt: skip
        path = workdir / "config.json"
        differ = differences(_training_fields(config), ConfigDict(_training_fields(first)), path, ignore=RESUMABLE)
        if differ:
            raise ValueError(f"{workdir} was trained with another config than {workdirs[0]}: " + "; ".join(differ))
    return configs


def evaluate_seeds(workdirs: list[Path], out: Path) -> dict:
    """Table I or II for the runs' seeds as one run's (check_runs), written into `out`: results.json's content."""
    configs = check_runs(workdirs)
    config = configs[0]
    check_eval(config.eval)
    data = load_datasets(config.data)
    print(data.report)
    model = make_model(config, data.train.num_actions)
    plates, ddns = [], []
    for workdir, run_config in zip(workdirs, configs, strict=True):
        check_split(data, workdir)
        plates.append(trained(model, restore(run_config, model, data, workdir, "best")))
        if config.eval.ddn:
            ddns.append(trained_ddn(run_config, workdir / "ddn", data))
    plate = merge(plates)
    ddn = merge(ddns) if ddns else None
    out.mkdir(parents=True, exist_ok=True)
    return write_table(config, out, data, plate, ddn, "best")


def merge(runs: list[Trained]) -> Trained:
    """One planner of every run's seeds, in order; its step is the list of the runs' checkpoint steps."""
    return Trained(runs[0].model, [variables for run in runs for variables in run.seeds], [run.step for run in runs])


def _training_fields(config: ConfigDict) -> dict:
    """The config without its seed and its eval block, which do not change what a seed's run trains."""
    fields = json.loads(config.to_json())
    del fields["seed"], fields["eval"]
    return fields


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", nargs="+", required=True, type=Path, metavar="WORKDIR")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    evaluate_seeds(args.runs, args.out)


if __name__ == "__main__":
    main()
