"""UR5 runs side by side in closed loop, paired: for each run's Table II (WORKDIR/results.json, which evaluate.py
writes), every PlaTe row's success on the training and the held-out appearances, and its difference to the first
run's same row on the same episodes (the bootstrap interval over the resamples of the episodes that Table II draws).
The runs must share their episodes and resamples: the same horizon, number of episodes, seed, resamples and level.

    python -m experiments.ur5_closed_loop --runs "NAME=WORKDIR" ...

WORKDIR may also name another checkpoint's Table II, WORKDIR/results_latest.json or results_STEP.json (what
`evaluate.py --checkpoint latest|STEP` writes).

Writes experiments/results/ur5_closed_loop.{json,md}, keeping the rows of runs not given this time that were paired
with the same first run.
"""

from __future__ import annotations

import json
from pathlib import Path

from experiments import parse_runs
from plate_jax import metrics
from plate_jax.reports.tables import interval_cell
from plate_jax.workdir import recorded_config

APPEARANCES = ("training", "held_out")


def load(workdir: Path) -> dict:
    """A run's Table II (WORKDIR/results.json, or the results file given) with the episodes' seed, or an error
    naming what is missing."""
    path, workdir = (workdir, workdir.parent) if workdir.suffix == ".json" else (workdir / "results.json", workdir)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no Table II; run evaluate.py on {workdir}")
    results = json.loads(path.read_text())
    if "episodes" not in results or not all(f"{a}_episodes" in results["methods"][0] for a in APPEARANCES):
        raise ValueError(f"{path}: not a Table II with per-episode successes; run evaluate.py on {workdir} again")
    config = recorded_config(workdir)
    return {**results, "seed": config.seed, "num_resamples": config.eval.num_resamples}


def compare(runs: dict[str, dict]) -> list[dict]:
    """One row per run and PlaTe method: success on each appearance set, and (after the first run) its difference
    to the first run's same method, paired on the resamples of the episodes that Table II draws."""
    (first_name, first), *_ = runs.items()
    shared = ("horizon", "episodes", "seed", "num_resamples", "level")
    for name, results in runs.items():
        if any(results[key] != first[key] for key in shared):
            raise ValueError(f"run {name!r} does not share {first_name!r}'s episodes and resamples {shared}: "
                             f"{[results[k] for k in shared]} against {[first[k] for k in shared]}")  # fmt: skip
    indices = metrics.resample_indices(first["episodes"], num_resamples=first["num_resamples"], seed=first["seed"])
    first_methods = {m["method"]: m for m in first["methods"]}
    rows = []
    for name, results in runs.items():
        for method in (m for m in results["methods"] if m["method"].startswith("PlaTe")):
            row = {"run": name, "method": method["method"]}
            for a in APPEARANCES:
                row[a], row[f"{a}_interval"] = method[a], method[f"{a}_interval"]
                if name != first_name:
                    baseline_N = first_methods[method["method"]][f"{a}_episodes"]
                    row[f"{a}_minus_first"], row[f"{a}_minus_first_interval"] = metrics.paired_difference(
                        method[f"{a}_episodes"], baseline_N, indices, first["level"]
                    )
            rows.append(row)
    return rows


def merged(earlier: list[dict], rows: list[dict]) -> list[dict]:
    """This call's rows, its first run's leading, with an earlier file's rows of the runs not given this time, kept
    where that file was paired with the same first run (its rows lead it too)."""
    first, given = rows[0]["run"], {r["run"] for r in rows}
    kept = [r for r in earlier if r["run"] not in given] if earlier and earlier[0]["run"] == first else []
    return [r for r in rows if r["run"] == first] + kept + [r for r in rows if r["run"] != first]


def markdown(rows: list[dict], first: str) -> str:
    lines = [
        "# UR5 runs in closed loop, paired",
        "",
        f"Success % [95% bootstrap interval over episodes]; minus {first!r}: the paired difference on the same "
        "episodes, in points. `python -m experiments.ur5_closed_loop --runs NAME=WORKDIR ...`",
        "",
        f"| run | method | training appearances | held-out | training, minus {first} | held-out, minus {first} |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        cells = [interval_cell(r, a) for a in APPEARANCES]
        cells += [interval_cell(r, f"{a}_minus_first", True) if r["run"] != first else "" for a in APPEARANCES]
        lines.append(f"| {r['run']} | {r['method']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    runs, out = parse_runs(__doc__, argv)
    first, path = next(iter(runs)), out / "ur5_closed_loop.json"
    earlier = json.loads(path.read_text()) if path.exists() else []
    rows = merged(earlier, compare({name: load(workdir) for name, workdir in runs.items()}))
    path.write_text(json.dumps(rows, indent=2) + "\n")
    (out / "ur5_closed_loop.md").write_text(markdown(rows, first))
    print(markdown(rows, first))


if __name__ == "__main__":
    main()
