"""Two decoding-time levers for UR5 open-loop planning, measured on the closed-loop validation episodes (never
test) of trained single-seed runs of configs/ur5_t*.py:

- test-time views: the planner fed V views of (o_1, o_g), view 0 the images themselves and the others shifted and
  recoloured as training augments them (plate_jax.augment, as the run's config.train asks: train.augment_shift,
  augment_colour, augment_tone, augment_shadow), the views' action log-probabilities averaged at every step of the
  beam search, as models.Ensemble averages seeds';
- goal reranking: the beam-10 plans reordered by log p(plan) - w * d, d the mean squared distance between the plan's
  last predicted state s_hat_{T+1} and the goal state f(o_g, o_g), and the plan whose d is least.

    python -m experiments.ur5_test_time --runs "NAME=WORKDIR" ...

Each run's best checkpoint plans (its moving average where it has one), on the validation episodes and images that
training's model selection uses. Writes experiments/results/ur5_test_time.{json,md}: open-loop success, each lever
minus the planner it changes (greedy or beam 10), paired on the episodes, and the runs' mean with a Student-t
interval across runs.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from experiments import main_over_runs, single_seed_ur5_run
from plate_jax import metrics
from plate_jax.data import ur5
from plate_jax.envs import closed_loop
from plate_jax.models import Ensemble
from plate_jax.planning import plan
from plate_jax.steps import Augmentation
from plate_jax.training import reaching_key

BEAM = 10
VIEWS = (16, 32)
GOAL_WEIGHTS = (1.0, 10.0, 100.0)
VIEW_KEY = 0  # the views' shifts and colours (the same V transforms for every episode)


@dataclasses.dataclass(frozen=True)
class Views:
    """A planner fed `num_views` views of (o_1, o_g), averaged inside the beam search (the planning interface)."""

    member: object
    num_views: int
    augmentation: Augmentation  # the views' transforms (its image fields)

    def apply(self, variables, *args, method: str):
        if method == "plan_step":  # every view's beams, with the one set of parameters
            tiled = jax.tree.map(lambda x: jnp.broadcast_to(x, (self.num_views, *x.shape)), variables["params"])
            return Ensemble(self.member).apply({"params": tiled}, *args, method="plan_step")
        obs_O, goal_O, num_beams, horizon = args
        both = jnp.broadcast_to(jnp.stack([obs_O, goal_O]).astype(jnp.float32), (self.num_views, 2, *obs_O.shape))
        views = self.augmentation.windows(both, jax.random.key(VIEW_KEY))
        views = views.at[0].set(both[0])

        def one(o, g):
            return self.member.apply(variables, o, g, num_beams, horizon, method="plan_start")

        states_VxS, carry = jax.vmap(one)(views[:, 0], views[:, 1])
        return states_VxS.reshape(-1), jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), carry)


@dataclasses.dataclass(frozen=True)
class GoalReranked:
    """Beam search, then the beams reordered by log_prob - weight * d (weight None: by d alone; see the module)."""

    model: object
    weight: float | None

    def __call__(self, variables, images_BxYxXx3, goals_BxYxXx3, horizon: int) -> jax.Array:
        beams = plan(self.model, variables, images_BxYxXx3, goals_BxYxXx3, horizon=horizon, beam_size=BEAM).beams

        windows = jnp.stack([images_BxYxXx3, goals_BxYxXx3], 1)
        goal_BxS = self.model.apply(variables, windows, goals_BxYxXx3, method=self.model.encode)[:, 1]  # f(o_g, o_g)
        d_BxK = ((beams.states[:, :, -1] - goal_BxS[:, None]) ** 2).mean(-1)
        score_BxK = -d_BxK if self.weight is None else beams.log_prob - self.weight * d_BxK
        best_B = jnp.where(jnp.isfinite(beams.log_prob), score_BxK, -jnp.inf).argmax(1)
        return jnp.take_along_axis(beams.actions, best_B[:, None, None], 1)[:, 0]


def planners(model, train) -> dict[str, tuple[object, str | None]]:
    """name -> (the closed-loop planner, the name of the planner it changes); the views augment as config.train
    `train` does."""
    rows = {
        "greedy": (closed_loop.BeamPlanner(model), None),
        f"beam {BEAM}": (closed_loop.BeamPlanner(model, BEAM), None),
    }
    for v in VIEWS:
        views = Views(model, v, Augmentation.from_config(train))
        rows[f"greedy, {v} views"] = (closed_loop.BeamPlanner(views), "greedy")
        rows[f"beam {BEAM}, {v} views"] = (closed_loop.BeamPlanner(views, BEAM), f"beam {BEAM}")
    for w in GOAL_WEIGHTS:
        rows[f"beam {BEAM}, reranked with goal weight {w:g}"] = (GoalReranked(model, w), f"beam {BEAM}")
    rows[f"beam {BEAM}, the plan nearest the goal"] = (GoalReranked(model, None), f"beam {BEAM}")
    return rows


def row(workdir: Path) -> dict:
    config, planner, env, setup = single_seed_ur5_run(workdir)
    horizon = config.data.horizon
    episodes, appearances = ur5.evaluation_setup(setup, env, horizon, split="val")
    indices = metrics.resample_indices(setup.num_val_episodes, seed=config.seed)
    success, result = {}, {"step": planner.step, "horizon": horizon, "episodes": setup.num_val_episodes, "planners": {}}
    for name, (closed, changes) in planners(planner.model, config.train).items():
        outcome = closed_loop.run(
            env,
            closed,
            planner.variables,
            episodes,
            appearances,
            reaching_key(config),
            horizon=horizon,
            size=setup.image_size,
        )
        success[name] = np.asarray(outcome[2], np.float64)
        entry = {"success": float(success[name].mean()), "changes": changes}
        if changes is not None:
            difference, interval = metrics.paired_difference(success[name], success[changes], indices)
            entry.update(difference=difference, interval=interval)
        result["planners"][name] = entry
        print(workdir, name, f"{100 * entry['success']:.0f}", flush=True)
    return result


def markdown(rows: dict) -> str:
    lines = [
        "# Decoding-time levers for UR5 open-loop planning, on the validation episodes",
        "",
        "Open-loop success % on each run's closed-loop validation episodes (training appearances), its best "
        "checkpoint; each lever minus the planner it changes, paired on the episodes [95% bootstrap interval], and "
        "over the runs of one T their mean [Student-t interval across runs]. "
        "`python -m experiments.ur5_test_time --runs NAME=WORKDIR ...`",
    ]
    for horizon in sorted({r["horizon"] for r in rows.values()}):
        runs = {name: r for name, r in rows.items() if r["horizon"] == horizon}
        episodes = {r["episodes"] for r in runs.values()}
        lines += ["", f"T = {horizon}, {' / '.join(map(str, sorted(episodes)))} episodes:", "",
                  "| planner | changes | " + " | ".join(runs) + " | mean | minus what it changes, mean |",
                  "| --- | --- | " + " | ".join("---" for _ in runs) + " | --- | --- |"]  # fmt: skip
        for name in next(iter(runs.values()))["planners"]:
            entries = [r["planners"][name] for r in runs.values()]
            changes = entries[0]["changes"]
            cells = [f"{100 * e['success']:.0f}" + ("" if changes is None else
                     f" ({100 * e['difference']:+.0f} [{100 * e['interval'][0]:+.0f}, {100 * e['interval'][1]:+.0f}])")
                     for e in entries]  # fmt: skip
            change = ""
            if changes is not None:
                d = np.array([e["difference"] for e in entries])
                spread = (
                    "" if len(d) < 2 else " [{:+.1f}, {:+.1f}]".format(*(100 * x for x in metrics.seed_interval(d)))
                )
                change = f"{100 * d.mean():+.1f}{spread}"
            mean = 100 * np.mean([e["success"] for e in entries])
            lines.append(f"| {name} | {changes or ''} | " + " | ".join(cells) + f" | {mean:.1f} | {change} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main_over_runs(__doc__, "ur5_test_time", row, markdown)
