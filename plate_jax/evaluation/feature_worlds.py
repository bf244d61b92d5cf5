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
from plate_jax.reports import figures, tables


def run(
    config: ml_collections.ConfigDict,
    workdir: Path,
    data: Datasets,
    plate: Trained,
    ddn: Trained | None,
    checkpoint: str | int,
) -> dict:
    """Table I for PlaTe's `checkpoint` and DDN (or None): results.json's content, written with results.md and the
    figures."""
    e, (train, val, test) = config.eval, (data.train, data.val, data.test)
    model, params, _ = plate

    def run_planner(m, p, windows, **options) -> np.ndarray:
        return planning.plan_set(m, p, windows, batch_size=config.train.eval_batch_size, **options)

    prior = jnp.asarray(planning.transition_log_prior(train.actions, train.num_actions))
    k = max(e.beam_sizes)

    def val_sr(**options) -> float:
        return metrics.compute(run_planner(model, params, val, beam_size=k, **options), val.actions)["sr"]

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
        plans[name] = run_planner(model, params, test, beam_size=size)
        plans[f"{name} + prior"] = run_planner(model, params, test, beam_size=size, **with_prior)
    plans[headline] = run_planner(model, params, test, beam_size=k, max_discrepancy=bound)
    plans[f"{headline} + prior"] = run_planner(model, params, test, beam_size=k, max_discrepancy=bound, **with_prior)
    comparisons = [
        (headline, "PlaTe, greedy"),
        (f"PlaTe, beam {k}", "PlaTe, greedy"),
        (headline, f"PlaTe, beam {k}"),
        (f"PlaTe, beam {k} + prior", f"PlaTe, beam {k}"),
        (f"PlaTe, beam {k} + prior", "PlaTe, greedy"),
    ]
    if ddn is not None:
        plans["DDN, greedy"] = run_planner(ddn.model, ddn.variables, test, beam_size=1)
        plans[f"DDN, beam {k}"] = run_planner(ddn.model, ddn.variables, test, beam_size=k)
        comparisons += [(headline, f"DDN, beam {k}"), ("PlaTe, greedy", "DDN, greedy")]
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
            row["differs_from_greedy"] = float(np.mean((plans[row["method"]] != plans["PlaTe, greedy"]).any(1)))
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
    tables.write(workdir, results, tables.table_i(results))
    figures.write_all(workdir, test, plans[headline], headline, e.num_examples)
    return results
