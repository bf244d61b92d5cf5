"""Table II: success in closed loop on the simulated UR5 evaluation episodes, under training and held-out
appearances, for PlaTe (open loop and replanning after each step), DDN, retrieval, random, all-None and the expert."""

from __future__ import annotations

from pathlib import Path

import jax
import ml_collections
import numpy as np

from plate_jax import metrics
from plate_jax.data import Datasets, ur5
from plate_jax.envs import closed_loop, reacher
from plate_jax.models import Trained
from plate_jax.readouts import fit_mlp, fit_ridge
from plate_jax.reports import figures, tables


def run(
    config: ml_collections.ConfigDict,
    workdir: Path,
    data: Datasets,
    plate: Trained,
    ddn: Trained | None,
    checkpoint: str | int,
) -> dict:
    """Table II for PlaTe and DDN (or None): results.json's content, written with results.md and the figures. With
    several seeds, a PlaTe or DDN row is the seeds' mean success on each episode, "seeds" holds each seed's success
    and their mean with a Student-t interval across seeds, and the seeds' ensemble (PlaTe's and DDN's) plans as one
    planner."""
    e, horizon, train = config.eval, config.data.horizon, data.train
    env, setup = reacher.ReacherConfig(**config.data.reacher), ur5.UR5Config(**config.data.ur5)
    k = max(e.beam_sizes)

    def beam(trained: Trained, size: int, replan: bool = False) -> list[tuple]:
        return [(closed_loop.BeamPlanner(trained.model, size), variables, replan) for variables in trained.seeds]

    def ensemble(trained: Trained, size: int, replan: bool = False) -> list[tuple]:
        """The seeds' action log-probabilities averaged inside the beam search: one plan per episode."""
        model, variables = trained.ensemble
        return [(closed_loop.BeamPlanner(model, size), variables, replan)]

    num_seeds = len(plate.seeds)
    together = f"ensemble of {num_seeds}"
    planners = {
        "PlaTe, greedy": beam(plate, 1),
        f"PlaTe, beam {k}": beam(plate, k),
        f"PlaTe, beam {k}, replanning after each step": beam(plate, k, replan=True),
    }
    if num_seeds > 1:
        planners[f"PlaTe, {together}, greedy"] = ensemble(plate, 1)
        planners[f"PlaTe, {together}, beam {k}"] = ensemble(plate, k)
        planners[f"PlaTe, {together}, beam {k}, replanning after each step"] = ensemble(plate, k, replan=True)
    if ddn is not None:
        planners[f"DDN, beam {k}"] = beam(ddn, k)
        planners[f"DDN, beam {k}, replanning after each step"] = beam(ddn, k, replan=True)
        if num_seeds > 1:  # DDN trained with the same seeds
            planners[f"DDN, {together}, beam {k}"] = ensemble(ddn, k)
            planners[f"DDN, {together}, beam {k}, replanning after each step"] = ensemble(ddn, k, replan=True)
    if e.readouts:
        ridge, _, _ = fit_ridge(train, data.val, e.ridge_alphas)
        mlp, _ = fit_mlp(train, data.val, **e.mlp, seed=config.seed)
        planners["Ridge read-out of (o_1, o_g), 16x16 pixels"] = [(closed_loop.ReadoutPlanner(), ridge, False)]
        planners["MLP read-out of (o_1, o_g), 16x16 pixels"] = [(closed_loop.ReadoutPlanner(), mlp, False)]
    planners["Retrieval (RB)"] = [(closed_loop.RetrievalPlanner(), (train.obs[:, [0, -1]], train.actions), False)]
    planners["Random"] = [(closed_loop.RandomPlanner(), jax.random.key(config.seed), False)]
    planners["All None"] = [(closed_loop.NonePlanner(), None, False)]

    run_key = jax.random.fold_in(jax.random.key(config.seed), 7)  # the same images and noise for every planner
    indices = metrics.resample_indices(setup.num_test_episodes, num_resamples=e.num_resamples, seed=config.seed)
    exact_random = f"Random, expected over all {len(reacher.ACTIONS)}^T plans (no execution noise)"
    rows = {name: {"method": name} for name in [*planners, exact_random, "Expert (true state)"]}
    shown, seeds_rows = {}, {}
    for appearance_set in ("training", "held_out"):
        episodes, appearances = ur5.evaluation_setup(setup, env, horizon, held_out=appearance_set == "held_out")
        outcomes = {
            name: [
                closed_loop.run(
                    env, planner, p, episodes, appearances, run_key, horizon=horizon, size=setup.image_size,
                    replan=replan,
                )
                for planner, p, replan in seeds
            ]
            for name, seeds in planners.items()
        }  # fmt: skip
        outcomes[exact_random] = [(None, None, closed_loop.random_success(env, episodes, horizon=horizon))]
        outcomes["Expert (true state)"] = [closed_loop.expert(env, episodes, run_key, horizon=horizon)]
        for name, seeds in outcomes.items():
            success_SxE = np.array([np.asarray(outcome[2], np.float64) for outcome in seeds])
            success = success_SxE.mean(0)
            if len(seeds) > 1:
                per_seed = success_SxE.mean(1)
                entry = seeds_rows.setdefault(
                    name, {"per_seed": [{"seed": config.seed + s} for s in range(len(seeds))]}
                )
                for seed_row, value in zip(entry["per_seed"], per_seed, strict=True):
                    seed_row[appearance_set] = float(value)
                entry[appearance_set] = {
                    "mean": float(per_seed.mean()),
                    "interval": metrics.seed_interval(per_seed, e.level),
                }
            rows[name][appearance_set] = float(success.mean())
            rows[name][f"{appearance_set}_episodes"] = success.tolist()  # for differences paired across runs
            resampled = np.array([success[i].mean() for i in indices])
            rows[name][f"{appearance_set}_interval"] = metrics.interval(resampled, e.level)
        shown[appearance_set] = (episodes, appearances, outcomes[f"PlaTe, beam {k}"][0][1])
    results = {
        "checkpoint": {"step": plate.step, "ddn_best_step": None if ddn is None else ddn.step},
        "horizon": horizon,
        "episodes": setup.num_test_episodes,
        "success_radius": env.success_radius,
        "level": e.level,
        "methods": list(rows.values()),
        "comparisons": comparisons(rows, k, indices, e.level, num_seeds),
    }
    if seeds_rows:
        results["seeds"] = seeds_rows
    tables.write(workdir, results, tables.table_ii(results), checkpoint)
    episodes, appearances, positions = shown["training"]
    figures.write_reaching(workdir, episodes, appearances, positions, setup.image_size, e.num_examples, checkpoint)
    return results


def comparisons(rows: dict[str, dict], k: int, indices: list[np.ndarray], level: float, num_seeds: int) -> list[dict]:
    """PlaTe's paired differences on the same episodes: beam k minus greedy, replanning minus beam k, each against
    DDN's same search and against the read-outs, and the ensemble against the seeds' mean, its own greedy plans and
    DDN's ensemble (the pairs whose rows exist)."""
    beam, replan = f"PlaTe, beam {k}", f"PlaTe, beam {k}, replanning after each step"
    ensemble, ddn_ensemble = f"PlaTe, ensemble of {num_seeds}", f"DDN, ensemble of {num_seeds}"
    pairs = [
        (beam, "PlaTe, greedy"),
        (replan, beam),
        (beam, f"DDN, beam {k}"),
        (replan, f"DDN, beam {k}, replanning after each step"),
        (beam, "Ridge read-out of (o_1, o_g), 16x16 pixels"),
        (beam, "MLP read-out of (o_1, o_g), 16x16 pixels"),
        (f"{ensemble}, greedy", "PlaTe, greedy"),
        (f"{ensemble}, beam {k}", beam),
        (f"{ensemble}, beam {k}", f"{ensemble}, greedy"),
        (f"{ensemble}, beam {k}", f"{ddn_ensemble}, beam {k}"),
        (f"{ensemble}, beam {k}, replanning after each step", replan),
        (f"{ensemble}, beam {k}, replanning after each step", f"{ddn_ensemble}, beam {k}, replanning after each step"),
    ]
    out = []
    for method, baseline in (pair for pair in pairs if pair[0] in rows and pair[1] in rows):
        row = {"method": method, "baseline": baseline}
        for a in ("training", "held_out"):
            a_N, b_N = rows[method][f"{a}_episodes"], rows[baseline][f"{a}_episodes"]
            row[a], row[f"{a}_interval"] = metrics.paired_difference(a_N, b_N, indices, level)
        out.append(row)
    return out
