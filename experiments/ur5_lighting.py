"""What UR5's held-out appearances cost, part by part, on the closed-loop validation episodes (never test), and
what a training change does to it:

- each run's best checkpoint (its moving average where it has one) plans greedily and with beam 10 in closed loop
  on its validation episodes under four appearances: training, the held-out light alone (training hues), the
  held-out hues alone (training light), and held-out. A held-out appearance is its training twin with the light
  from the other side and the other half of the hue circle (envs/render.py): every other draw is shared, so each
  part is changed alone;
- each appearance minus training, paired on the episodes; over the seeds, the mean of each seed's first run; and each
  later run minus the first run of its seed, paired (the same data.ur5, hence episodes and appearances, and the same
  config.seed, hence pixel and execution noise); where a lever (a run's name less its ", seed N") has such pairs
  on two seeds or more, the mean of its paired differences [Student-t interval across the seeds].

    python -m experiments.ur5_lighting --runs "NAME=WORKDIR" ...

Writes experiments/results/ur5_lighting.{json,md}.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from experiments import main_over_runs, single_seed_ur5_run
from plate_jax import metrics
from plate_jax.data import ur5
from plate_jax.envs import closed_loop, render
from plate_jax.training import reaching_key

BEAM = 10
LIGHT = ("light",)
HUES = ("block", "floor", "sky", "distractor_colour")


def appearances(training: render.Appearance, held_out: render.Appearance) -> dict[str, render.Appearance]:
    """The four appearances of the module docstring, from twin draws that differ in LIGHT and HUES alone."""
    differ = [f for f in training._fields if not np.array_equal(getattr(training, f), getattr(held_out, f))]
    if not set(differ) <= set(LIGHT + HUES):
        raise ValueError(f"held-out appearances differ from their training twins in {differ}, not only {LIGHT + HUES}")
    take = lambda fields: training._replace(**{f: getattr(held_out, f) for f in fields})  # noqa: E731
    return {"training": training, "held-out light": take(LIGHT), "held-out hues": take(HUES), "held-out": held_out}


def row(workdir: Path) -> dict:
    config, planner, env, setup = single_seed_ur5_run(workdir)
    horizon = config.data.horizon
    episodes, training = ur5.evaluation_setup(setup, env, horizon, split="val")
    _, held_out = ur5.evaluation_setup(setup, env, horizon, split="val", held_out=True)
    result = {"step": planner.step, "horizon": horizon, "seed": config.seed, "setup": dict(config.data.ur5),
              "success": {}}  # fmt: skip
    for planner_name, closed in (("greedy", closed_loop.BeamPlanner(planner.model)),
                                 (f"beam {BEAM}", closed_loop.BeamPlanner(planner.model, BEAM))):  # fmt: skip
        for name, appearance in appearances(training, held_out).items():
            outcome = closed_loop.run(
                env, closed, planner.variables, episodes, appearance, reaching_key(config), horizon=horizon,
                size=setup.image_size,
            )  # fmt: skip
            result["success"][f"{planner_name}, {name}"] = np.asarray(outcome[2]).astype(int).tolist()
            print(workdir, planner_name, name, f"{100 * np.mean(outcome[2]):.0f}", flush=True)
    return result


def _difference(a: list[int], b: list[int], seed: int) -> str:
    indices = metrics.resample_indices(len(a), seed=seed)
    d, (low, high) = metrics.paired_difference(np.asarray(a, np.float64), np.asarray(b, np.float64), indices)
    return f"{100 * d:+.0f} [{100 * low:+.0f}, {100 * high:+.0f}]"


def markdown(rows: dict) -> str:
    lines = [
        "# What UR5's held-out appearances cost, on the validation episodes",
        "",
        "Closed-loop success % of each run's best checkpoint on its validation episodes; in brackets that appearance "
        "minus training, paired on the episodes [95% bootstrap interval]. Per T, the mean over the first run of each "
        "seed [Student-t interval across those runs], then each later run minus its seed's first run, paired on the "
        "same episodes, and a lever's mean of those differences over its seeds [Student-t interval]. "
        "`python -m experiments.ur5_lighting --runs NAME=WORKDIR ...`",
    ]
    for horizon in sorted({r["horizon"] for r in rows.values()}):
        runs = {name: r for name, r in rows.items() if r["horizon"] == horizon}
        columns = list(next(iter(runs.values()))["success"])
        lines += ["", f"T = {horizon}:", "", "| run | step | " + " | ".join(columns) + " |",
                  "| --- | --- | " + " | ".join("---" for _ in columns) + " |"]  # fmt: skip
        firsts, later = {}, []
        for name, r in runs.items():
            cells = []
            for column in columns:
                success, training = r["success"][column], r["success"][_training(column)]
                cell = f"{100 * np.mean(success):.0f}"
                if column != _training(column):
                    cell += f" ({_difference(success, training, r['seed'])})"
                cells.append(cell)
            lines.append(f"| {name} | {r['step']} | " + " | ".join(cells) + " |")
            key = (r["seed"], json.dumps(r["setup"], sort_keys=True))
            if key in firsts:
                later.append((name, r, firsts[key]))
            else:
                firsts[key] = (name, r)
        if len(firsts) > 1:
            cells = []
            for column in columns:
                success = np.array([np.mean(r["success"][column]) for _, r in firsts.values()])
                cell = f"{100 * success.mean():.1f}"
                if column != _training(column):
                    d = success - np.array([np.mean(r["success"][_training(column)]) for _, r in firsts.values()])
                    low, high = metrics.seed_interval(d)
                    cell += f" ({100 * d.mean():+.1f} [{100 * low:+.1f}, {100 * high:+.1f}])"
                cells.append(cell)
            lines.append(f"| the mean of {len(firsts)} seeds' first runs |  | " + " | ".join(cells) + " |")
        levers = {}
        for name, r, (first_name, first) in later:
            cells = [_difference(r["success"][c], first["success"][c], r["seed"]) for c in columns]
            lines.append(f"| {name} minus {first_name} |  | " + " | ".join(cells) + " |")
            lever = (_lever(name, r["seed"]), _lever(first_name, first["seed"]))
            levers.setdefault(lever, []).append((r, first))
        for (lever, baseline), pairs in levers.items():
            if len({r["seed"] for r, _ in pairs}) < 2:
                continue
            cells = []
            for column in columns:
                d = np.array([np.mean(r["success"][column]) - np.mean(first["success"][column]) for r, first in pairs])
                low, high = metrics.seed_interval(d)
                cells.append(f"{100 * d.mean():+.1f} [{100 * low:+.1f}, {100 * high:+.1f}]")
            lines.append(f"| {lever} minus {baseline}, the mean of {len(pairs)} seeds |  | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _lever(name: str, seed: int) -> str:
    """A run's name less its seed ("cosine, seed 1" -> "cosine"): the runs of one lever over seeds."""
    return name.removesuffix(f", seed {seed}")


def _training(column: str) -> str:
    """The training-appearance column of the same planner ("greedy, held-out" -> "greedy, training")."""
    return column.split(", ")[0] + ", training"


if __name__ == "__main__":
    main_over_runs(__doc__, "ur5_lighting", row, markdown)
