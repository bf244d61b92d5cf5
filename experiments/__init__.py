"""Experiments whose tables the README quotes; each writes experiments/results/NAME.{json,md}."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

RESULTS = Path(__file__).parent / "results"


def main_over_runs(doc: str, name: str, row: Callable[[Path], dict], markdown: Callable[[dict], str]) -> None:
    """The command line of a per-run experiment: --runs WORLD=WORKDIR ...; row(workdir) for each, kept in
    RESULTS/NAME.json beside the rows of worlds not given this time, and markdown(rows) in RESULTS/NAME.md."""
    parser = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    parser.add_argument("--runs", nargs="+", required=True, help="WORLD=WORKDIR, each evaluated by evaluate.py")
    args = parser.parse_args()
    path = RESULTS / f"{name}.json"
    rows = json.loads(path.read_text()) if path.exists() else {}
    for spec in args.runs:
        world, _, workdir = spec.partition("=")
        if not workdir:
            parser.error(f"--runs takes WORLD=WORKDIR, got {spec!r}")
        rows[world] = row(Path(workdir))
    path.write_text(json.dumps(rows, indent=2) + "\n")
    (RESULTS / f"{name}.md").write_text(markdown(rows))
    print(markdown(rows))
