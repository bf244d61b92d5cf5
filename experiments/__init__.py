"""Experiments whose tables the README quotes; each writes experiments/results/NAME.{json,md}."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

from plate_jax.data import ur5
from plate_jax.envs import reacher
from plate_jax.models import Ensemble
from plate_jax.planner import load_planner
from plate_jax.workdir import recorded_config

RESULTS = Path(__file__).parent / "results"


def single_seed_ur5_run(workdir: Path):
    """A UR5 run's recorded config, its best checkpoint's Planner, and its simulator and data setups; a run of
    several seeds is refused."""
    config = recorded_config(workdir)
    planner = load_planner(workdir)
    if isinstance(planner.model, Ensemble):
        raise ValueError(f"{workdir}: a run of {config.train.num_seeds} seeds; give single-seed runs")
    return config, planner, reacher.ReacherConfig(**config.data.reacher), ur5.UR5Config(**config.data.ur5)


def main_over_runs(doc: str, name: str, row: Callable[[Path], dict], markdown: Callable[[dict], str]) -> None:
    """The command line of a per-run experiment (parse_runs; the runs evaluated by evaluate.py): row(workdir) for
    each, kept in OUT/NAME.json beside the rows of runs not given this time, and markdown(rows) in OUT/NAME.md."""
    runs, out = parse_runs(doc)
    path = out / f"{name}.json"
    rows = json.loads(path.read_text()) if path.exists() else {}
    for world, workdir in runs.items():
        rows[world] = row(workdir)
    path.write_text(json.dumps(rows, indent=2) + "\n")
    (out / f"{name}.md").write_text(markdown(rows))
    print(markdown(rows))


def parse_runs(doc: str, argv: list[str] | None = None) -> tuple[dict[str, Path], Path]:
    """An experiment's command line, --runs NAME=WORKDIR ... [--out RESULTS]: {name: workdir} in order (a name may
    hold "="; a spec without one is refused) and the folder the results go to."""
    parser = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    parser.add_argument("--runs", nargs="+", required=True, metavar="NAME=WORKDIR")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    runs = {}
    for spec in args.runs:
        name, _, workdir = spec.rpartition("=")
        if not name or not workdir:
            parser.error(f"--runs takes NAME=WORKDIR, got {spec!r}")
        runs[name] = Path(workdir)
    args.out.mkdir(parents=True, exist_ok=True)
    return runs, args.out
