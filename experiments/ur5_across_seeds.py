"""UR5 runs of one config over seeds: for each run's Table II (WORKDIR/results.json, one seed each, evaluated on the
episodes its config.seed draws), every method's success and every paired difference evaluate.py computed (PlaTe
against DDN, beam 10 against greedy, ...), then the runs' mean with a Student-t interval across them (each seed one
sample; each run's own cells keep their bootstrap interval over episodes).

    python -m experiments.ur5_across_seeds --runs "seed 0=WORKDIR" "seed 1=WORKDIR" ...

Writes experiments/results/ur5_across_seeds.{json,md}; a method or pair that some run lacks is left out.
"""

from __future__ import annotations

import json

import numpy as np

from experiments import parse_runs
from experiments.ur5_closed_loop import APPEARANCES, load
from plate_jax import metrics
from plate_jax.reports.tables import interval_cell


def summarise(runs: dict[str, dict]) -> dict:
    """Each method's success and each paired difference, per run and as the runs' mean with its interval across
    them; refused unless the runs share their horizon, episode count and level and differ in their seeds."""
    (first_name, first), *_ = runs.items()
    for name, results in runs.items():
        if any(results[key] != first[key] for key in ("horizon", "episodes", "level")):
            raise ValueError(f"run {name!r} does not share {first_name!r}'s horizon, episodes and level")
    seeds = [results["seed"] for results in runs.values()]
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"the runs must be distinct seeds, got seeds {seeds} for runs {list(runs)}")

    def across(part: str, key) -> list[dict]:
        by_run = [{key(row): row for row in results[part]} for results in runs.values()]
        rows = []
        for k, first_row in by_run[0].items():
            if not all(k in run_rows for run_rows in by_run):
                continue
            per_run = [run_rows[k] for run_rows in by_run]
            row = {field: first_row[field] for field in ("method", "baseline") if field in first_row}
            for a in APPEARANCES:
                values = [r[a] for r in per_run]
                row[f"{a}_runs"] = [{a: r[a], f"{a}_interval": r[f"{a}_interval"]} for r in per_run]
                row[a], row[f"{a}_interval"] = float(np.mean(values)), metrics.seed_interval(values, first["level"])
            rows.append(row)
        return rows

    return {
        "runs": list(runs),
        "seeds": seeds,
        "level": first["level"],
        "methods": across("methods", lambda row: row["method"]),
        "comparisons": across("comparisons", lambda row: (row["method"], row["baseline"])),
    }


def table(rows: list[dict], runs: list[str], differences: bool) -> list[str]:
    """Markdown rows: per method (and baseline) and appearance set, each run's cell, then the mean's."""
    head = ["method", *(["minus"] if differences else []), "appearances", *runs, "mean"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for row in rows:
        for a in APPEARANCES:
            cells = [row["method"], *([row["baseline"]] if differences else []), a.replace("_", "-")]
            cells += [interval_cell(r, a, differences) for r in row[f"{a}_runs"]] + [interval_cell(row, a, differences)]
            lines.append("| " + " | ".join(cells) + " |")
    return lines


def markdown(summary: dict) -> str:
    lines = [
        "# UR5 over seeds",
        "",
        "Each run's success % [95% bootstrap interval over its episodes], then the runs' mean [95% Student-t interval "
        "across them]; below, each run's paired differences in points, the same way. "
        "`python -m experiments.ur5_across_seeds --runs NAME=WORKDIR ...`",
        "",
        *table(summary["methods"], summary["runs"], differences=False),
        "",
        *table(summary["comparisons"], summary["runs"], differences=True),
    ]
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    runs, out = parse_runs(__doc__, argv)
    summary = summarise({name: load(workdir) for name, workdir in runs.items()})
    (out / "ur5_across_seeds.json").write_text(json.dumps(summary, indent=2) + "\n")
    (out / "ur5_across_seeds.md").write_text(markdown(summary))
    print(markdown(summary))


if __name__ == "__main__":
    main()
