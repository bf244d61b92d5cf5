"""Table I: every planner on the test windows of a feature world (a CrossTask release or a generated one).

PlaTe is planned at each beam size, with the paper's discrepancy constraint and with a transition prior (their
settings chosen on validation SR at the largest beam, never on test), beside the baselines: DDN (trained by the same
loop), retrieval, the most frequent training T-gram, and random. Intervals come from a bootstrap over test videos;
comparisons are paired (the same resamples for both planners).
"""

from __future__ import annotations

from pathlib import Path

import jax.numpy as jnp
import ml_collections
import numpy as np

from plate_jax import baselines, metrics, planning
from plate_jax.data import Datasets
from plate_jax.models import Trained
from plate_jax.readouts import fit_mlp, fit_ridge
from plate_jax.reports import figures, tables

RIDGE, MLP = "Ridge read-out of (o_1, o_g)", "MLP read-out of (o_1, o_g)"


def run(
    config: ml_collections.ConfigDict,
    workdir: Path,
    data: Datasets,
    plate: Trained,
    ddn: Trained | None,
    checkpoint: str | int,
) -> dict:
    """Table I for PlaTe's `checkpoint` and DDN (or None): results.json's content, written with results.md and the
    figures. With several seeds, a PlaTe or DDN row is the seeds' mean, and the seeds' ensemble has rows of its own."""
    e, (train, val, test) = config.eval, (data.train, data.val, data.test)
    num_seeds = len(plate.seeds)

    def run_planner(planner: Trained, windows, **options) -> np.ndarray:
        """Plans [N, T] of one seed, [S, N, T] of several."""
        plans = [planning.plan_set(planner.model, variables, windows, batch_size=config.train.eval_batch_size,
                                   **options) for variables in planner.seeds]  # fmt: skip
        return plans[0] if len(plans) == 1 else np.stack(plans)

    def run_ensemble(windows, **options) -> np.ndarray:
        model, variables = plate.ensemble
        return planning.plan_set(model, variables, windows, batch_size=config.train.eval_batch_size, **options)

    prior = jnp.asarray(planning.transition_log_prior(train.actions, train.num_actions))
    k = max(e.beam_sizes)

    def val_sr(**options) -> float:
        return metrics.compute(run_planner(plate, val, beam_size=k, **options), val.actions)["sr"]

    sweep = {
        "none": val_sr(),
        "prior_weight": {w: val_sr(log_prior=prior, prior_weight=w) for w in sorted(e.prior_weights)},
        "max_discrepancy": {d: val_sr(max_discrepancy=d) for d in sorted(e.max_discrepancies, reverse=True)},
    }
    # ties go to the weakest intervention: the smallest weight, the loosest bound
    weight = max(sweep["prior_weight"], key=sweep["prior_weight"].get)
    bound = max(sweep["max_discrepancy"], key=sweep["max_discrepancy"].get)
    with_prior = {"log_prior": prior, "prior_weight": weight}

    plans, headline = {}, f"PlaTe, beam {k}, discrepancy <= {bound}"
    for size in sorted(e.beam_sizes):
        name = "PlaTe, greedy" if size == 1 else f"PlaTe, beam {size}"
        plans[name] = run_planner(plate, test, beam_size=size)
        plans[f"{name} + prior"] = run_planner(plate, test, beam_size=size, **with_prior)
    plans[headline] = run_planner(plate, test, beam_size=k, max_discrepancy=bound)
    plans[f"{headline} + prior"] = run_planner(plate, test, beam_size=k, max_discrepancy=bound, **with_prior)
    comparisons = [
        (headline, "PlaTe, greedy"),
        (f"PlaTe, beam {k}", "PlaTe, greedy"),
        (headline, f"PlaTe, beam {k}"),
        (f"PlaTe, beam {k} + prior", f"PlaTe, beam {k}"),
        (f"PlaTe, beam {k} + prior", "PlaTe, greedy"),
    ]
    if num_seeds > 1:
        ensemble = f"PlaTe, ensemble of {num_seeds}"
        plans[f"{ensemble}, greedy"] = run_ensemble(test, beam_size=1)
        plans[f"{ensemble}, beam {k}"] = run_ensemble(test, beam_size=k)
        plans[f"{ensemble}, beam {k} + prior"] = run_ensemble(test, beam_size=k, **with_prior)
        comparisons += [
            (f"{ensemble}, greedy", "PlaTe, greedy"),
            (f"{ensemble}, beam {k} + prior", f"PlaTe, beam {k} + prior"),
            (f"{ensemble}, beam {k}", f"{ensemble}, greedy"),
        ]
    if ddn is not None:
        plans["DDN, greedy"] = run_planner(ddn, test, beam_size=1)
        plans[f"DDN, beam {k}"] = run_planner(ddn, test, beam_size=k)
        comparisons += [(headline, f"DDN, beam {k}"), ("PlaTe, greedy", "DDN, greedy")]
    readouts = {}
    if e.readouts:
        ridge, alpha, ridge_val = fit_ridge(train, val, e.ridge_alphas)
        mlp, mlp_val = fit_mlp(train, val, **e.mlp, seed=config.seed)
        plans[RIDGE] = ridge.plans(test)
        plans[MLP] = mlp.plans(test)
        readouts = {
            "ridge": {"alpha": alpha, "validation_sr": [[a, sr] for a, sr in ridge_val.items()]},
            "mlp": {"epochs": len(mlp_val), "best_epoch": int(np.argmax(mlp_val)) + 1, "validation_sr": mlp_val},
        }
        comparisons += [(headline, RIDGE), (headline, MLP)]
    plans["Retrieval (RB)"] = baselines.retrieval_plans(train, test)
    plans["Most frequent T-gram"] = baselines.most_frequent_plans(train, test)
    plans["Most frequent T-gram of the true task (oracle)"] = baselines.most_frequent_plans(train, test, by_task=True)
    plans["Random"] = baselines.random_plans(train, test, seed=config.seed)

    methods, differences = metrics.planner_table(
        plans,
        test.actions,
        comparisons,
        groups=test.video,
        batch_size=e.miou_batch_size,
        num_resamples=e.num_resamples,
        level=e.level,
        seed=config.seed,
    )
    for row in methods:
        if row["method"].startswith("PlaTe"):
            row["differs_from_greedy"] = float(np.mean((plans[row["method"]] != plans["PlaTe, greedy"]).any(-1)))
    results = {
        "checkpoint": {"which": checkpoint, "step": plate.step, "ddn_best_step": None if ddn is None else ddn.step},
        "horizon": test.horizon,
        "test_windows": len(test),
        "test_videos": len(np.unique(test.video)),
        "miou_batch_size": e.miou_batch_size,
        "level": e.level,
        "num_resamples": e.num_resamples,
        "chosen_on_validation": {"beam_size": k, "prior_weight": weight, "max_discrepancy": bound},
        "validation_sr": {
            key: value if key == "none" else [[x, sr] for x, sr in value.items()] for key, value in sweep.items()
        },
        "methods": methods,
        "comparisons": differences,
    }
    if readouts:
        results["readouts"] = readouts
    if num_seeds > 1:
        results["seeds"] = seed_rows(plans, test.actions, config.seed, e.level)
    tables.write(workdir, results, tables.table_i(results), checkpoint)
    shown = plans[headline] if num_seeds == 1 else plans[headline][0]
    figures.write_all(workdir, test, shown, headline, e.num_examples, checkpoint)
    return results


def seed_rows(plans: dict[str, np.ndarray], gt_NxT: np.ndarray, first_seed: int, level: float) -> dict:
    """For each planner with a seed axis [S, N, T]: every seed's metrics, and their mean with a Student-t interval
    across the seeds (the seeds' spread, beside the table's bootstrap over test videos)."""
    out = {}
    for name, plans_SxNxT in plans.items():
        if np.ndim(plans_SxNxT) != 3:
            continue
        per_seed = [metrics.compute(seed_plans, gt_NxT) for seed_plans in plans_SxNxT]
        summary = {
            key: {"mean": float(np.mean(values)), "interval": metrics.seed_interval(values, level)}
            for key, values in ((key, [m[key] for m in per_seed]) for key in per_seed[0])
        }
        out[name] = {"per_seed": [{"seed": first_seed + s, **m} for s, m in enumerate(per_seed)], **summary}
    return out
