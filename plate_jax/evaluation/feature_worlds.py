"""Table I: every planner on the test windows of a feature world (a CrossTask release or a generated one).

PlaTe is planned at each beam size, with the paper's discrepancy constraint and with a transition prior (their
settings chosen on validation SR at the largest beam, never on test), beside the baselines: DDN (trained by the same
loop), retrieval, the most frequent training T-gram, and random. Intervals come from a bootstrap over test videos;
comparisons are paired (the same resamples for both planners).
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np

from plate_jax import baselines, metrics, planning
from plate_jax.data import Datasets
from plate_jax.evaluation import predictions
from plate_jax.models import Trained
from plate_jax.readouts import fit_mlp, fit_ridge, fit_task_classifier, task_actions
from plate_jax.reports import checkpoint_suffix, figures, tables

RIDGE, MLP = "Ridge read-out of (o_1, o_g)", "MLP read-out of (o_1, o_g)"
VITERBI = f"{MLP} + prior, Viterbi"


def _share(log_prob_NxK, temperature: float = 1.0) -> np.ndarray:
    return metrics.beam_probabilities(log_prob_NxK, temperature)[:, 0]


# the calibration maps of the best beam's probability: fit(log_prob_NxK, correct_N) -> parameters, and
# confidence(log_prob_NxK, parameters) -> [N]; evaluate.py fits both on validation and picks the one whose ECE on
# held-out validation videos is lower (ties, or a single validation video: temperature)
CALIBRATIONS = {
    "temperature": (lambda lp, c: (metrics.fit_temperature(lp, c),), lambda lp, p: _share(lp, *p)),
    "platt": (lambda lp, c: metrics.fit_platt(_share(lp), c), lambda lp, p: metrics.platt_scale(_share(lp), *p)),
}
CALIBRATION_HALVINGS = 50


def run(
    config: ml_collections.ConfigDict,
    workdir: Path,
    data: Datasets,
    plate: Trained,
    ddn: Trained | None,
    checkpoint: str | int,
) -> dict:
    """Table I for PlaTe's `checkpoint` and DDN (or None): results.json's content, written with results.md, the
    figures and every planner's test plans (predictions.npz, from which `score` recomputes the results alone). With
    several seeds, a PlaTe or DDN row is the seeds' mean, and the seeds' ensemble has rows of its own."""
    saved = predict(config, data, plate, ddn, checkpoint)
    predictions.write(workdir / f"predictions{checkpoint_suffix(checkpoint)}.npz", saved)
    results = score(saved)
    tables.write(workdir, results, tables.table_i(results), checkpoint)
    test, headline = data.test, saved.meta["headline"]
    shown = saved.plans[headline] if saved.plans[headline].ndim == 2 else saved.plans[headline][0]
    figures.write_all(workdir, test, shown, headline, config.eval.num_examples, checkpoint)
    figures.write_reliability(workdir, results["plan_probabilities"], checkpoint)
    return results


def predict(config, data: Datasets, plate: Trained, ddn: Trained | None, checkpoint) -> predictions.Predictions:
    """Every planner's test plans, PlaTe's beams and the true plans' log-probabilities, with the settings chosen on
    validation (never on test)."""
    e, (train, val, test) = config.eval, (data.train, data.val, data.test)
    num_seeds, batch_size = len(plate.seeds), config.train.eval_batch_size

    def run_planner(planner: Trained, windows, **options) -> np.ndarray:
        """Plans [N, T] of one seed, [S, N, T] of several."""
        plans = [planning.plan_set(planner.model, variables, windows, batch_size=batch_size, **options)
                 for variables in planner.seeds]  # fmt: skip
        return plans[0] if len(plans) == 1 else np.stack(plans)

    def run_ensemble(windows, **options) -> np.ndarray:
        model, variables = plate.ensemble
        return planning.plan_set(model, variables, windows, batch_size=batch_size, **options)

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
    meta = {"task_classifier": None}
    if len(train.task_names) > 1:  # task-aware search, with a task classifier of (o_1, o_g)
        classifier, meta["task_classifier"] = fit_task_classifier(train, val, e.ridge_alphas)
        allowed = jnp.asarray(task_actions(train))
        val_tasks, test_tasks = classifier.log_probs_of(val), classifier.log_probs_of(test)
        top_ks = sorted({min(m, len(train.task_names)) for m in e.task_top_ks})
        meta["task_classifier"]["validation_sr"] = []
        for m in top_ks:
            options = {"beam_size": k, "task_actions": allowed, "task_top_k": m}
            name = f"PlaTe, beam {k}, task-aware (top {m} task{'s' if m > 1 else ''})"
            val_plans = run_planner(plate, val, per_window={"task_log_probs": val_tasks}, **options)
            meta["task_classifier"]["validation_sr"].append([m, metrics.compute(val_plans, val.actions)["sr"]])
            plans[name] = run_planner(plate, test, per_window={"task_log_probs": test_tasks}, **options)
            comparisons += [(name, f"PlaTe, beam {k}"), (name, headline), (name, f"PlaTe, beam {k} + prior")]
        predicted_task = test_tasks.argmax(1)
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
    if e.readouts:
        ridge, alpha, ridge_val = fit_ridge(train, val, e.ridge_alphas)
        mlp, mlp_val = fit_mlp(train, val, **e.mlp, seed=config.seed)
        plans[RIDGE] = ridge.plans(test)
        plans[MLP] = mlp.plans(test)
        meta["readouts"] = {
            "ridge": {"alpha": alpha, "validation_sr": [[a, sr] for a, sr in ridge_val.items()]},
            "mlp": {"epochs": len(mlp_val), "best_epoch": int(np.argmax(mlp_val)) + 1, "validation_sr": mlp_val},
        }
        comparisons += [(headline, RIDGE), (headline, MLP)]
        # the MLP's per-position log-probabilities with the transition prior: a first-order scorer, decoded exactly
        unary = {name: jax.nn.log_softmax(mlp.scores(w.obs[:, 0], w.obs[:, -1]), -1)
                 for name, w in (("val", val), ("test", test))}  # fmt: skip
        viterbi_val = {w: metrics.compute(planning.viterbi(unary["val"], prior, w)[0], val.actions)["sr"]
                       for w in (0.0, *sorted(e.prior_weights))}  # fmt: skip
        viterbi_weight = max(viterbi_val, key=viterbi_val.get)
        meta["viterbi"] = {"prior_weight": viterbi_weight, "validation_sr": [[w, sr] for w, sr in viterbi_val.items()]}
        plans[VITERBI] = np.asarray(planning.viterbi(unary["test"], prior, viterbi_weight)[0])
        beams = planning.first_order_beams(unary["test"], prior, viterbi_weight, beam_size=k)
        plans[f"{MLP} + prior, beam {k}"] = np.asarray(beams.actions[:, 0])
        comparisons += [(VITERBI, MLP)]
    plans["Retrieval (RB)"] = baselines.retrieval_plans(train, test)
    plans["Most frequent T-gram"] = baselines.most_frequent_plans(train, test)
    plans["Most frequent T-gram of the true task (oracle)"] = baselines.most_frequent_plans(train, test, by_task=True)
    plans["Random"] = baselines.random_plans(train, test, seed=config.seed)

    # plan-level probabilities: the beams of PlaTe at beam K (the ensemble's with several seeds), calibrated on val
    model, variables = plate.ensemble if num_seeds > 1 else (plate.model, plate.seeds[0])
    val_beams = planning.plan_set(model, variables, val, batch_size=batch_size, beam_size=k, beams=True)
    test_beams = planning.plan_set(model, variables, test, batch_size=batch_size, beam_size=k, beams=True)
    val_correct = (val_beams.actions[:, 0] == val.actions).all(-1)
    fitted, held_out = {}, {}
    for name, (fit, confidence) in CALIBRATIONS.items():
        fitted[name] = fit(val_beams.log_prob, val_correct)
        held_out[name] = metrics.held_out_ece(fit, confidence, val_beams.log_prob, val_correct, val.video,
                                              halvings=CALIBRATION_HALVINGS, seed=config.seed).mean()  # fmt: skip
    calibration = {
        "planner": "ensemble" if num_seeds > 1 else "PlaTe",
        "beam_size": k,
        "temperature": fitted["temperature"][0],
        "platt": list(fitted["platt"]),
        "validation_ece": {name: float(ece) for name, ece in held_out.items()},
        "chosen": "platt" if held_out["platt"] < held_out["temperature"] else "temperature",
    }
    arrays = {
        "beam_actions": test_beams.actions,
        "beam_log_prob": test_beams.log_prob,
        "true_log_prob": planning.plan_set_log_prob(model, variables, test, batch_size=batch_size),
    }
    if meta["task_classifier"] is not None:
        arrays["task_log_probs"] = test_tasks
        arrays["predicted_task"] = predicted_task
    meta.update(
        {
            "checkpoint": {"which": checkpoint, "step": plate.step, "ddn_best_step": None if ddn is None else ddn.step},
            "headline": headline,
            "beam_size": k,
            "num_actions": train.num_actions,
            "first_seed": config.seed,
            "miou_batch_size": e.miou_batch_size,
            "level": e.level,
            "num_resamples": e.num_resamples,
            "seed": config.seed,
            "comparisons": comparisons,
            "chosen_on_validation": {"beam_size": k, "prior_weight": weight, "max_discrepancy": bound},
            "validation_sr": {
                key: value if key == "none" else [[x, sr] for x, sr in value.items()] for key, value in sweep.items()
            },
            "calibration": calibration,
            "data": {key: config.data[key] for key in ("source", "split", "vocabulary")},
        }
    )
    return predictions.Predictions.of_test(test, plans, arrays, meta)


def score(saved: predictions.Predictions) -> dict:
    """results.json's content from saved predictions alone: every planner's metrics with bootstrap intervals over
    test videos, the paired differences, the seeds' rows, the plan-level probabilities and the task classifier's
    accuracy (what was chosen on validation is copied from the predictions' meta)."""
    m, plans, gt_NxT = saved.meta, saved.plans, saved.true_actions
    methods, differences = metrics.planner_table(
        plans,
        gt_NxT,
        [tuple(pair) for pair in m["comparisons"]],
        groups=saved.video,
        batch_size=m["miou_batch_size"],
        num_resamples=m["num_resamples"],
        level=m["level"],
        seed=m["seed"],
    )
    for row in methods:
        if row["method"].startswith("PlaTe"):
            row["differs_from_greedy"] = float(np.mean((plans[row["method"]] != plans["PlaTe, greedy"]).any(-1)))
    results = {
        "checkpoint": m["checkpoint"],
        "horizon": gt_NxT.shape[1],
        "test_windows": len(gt_NxT),
        "test_videos": len(np.unique(saved.video)),
        "miou_batch_size": m["miou_batch_size"],
        "level": m["level"],
        "num_resamples": m["num_resamples"],
        "chosen_on_validation": m["chosen_on_validation"],
        "validation_sr": m["validation_sr"],
        "methods": methods,
        "comparisons": differences,
        "plan_probabilities": plan_probabilities(saved),
    }
    if "readouts" in m:
        results["readouts"] = m["readouts"]
        k = m["beam_size"]
        agree = float((plans[VITERBI] == plans[f"{MLP} + prior, beam {k}"]).all(-1).mean())
        results["viterbi"] = {**m["viterbi"], f"beam_{k}_agrees": agree}
    if m["task_classifier"] is not None:
        right = saved.arrays["predicted_task"] == saved.true_task
        results["task_classifier"] = {**m["task_classifier"], "test_accuracy": float(right.mean())}
    if any(np.ndim(p) == 3 for p in plans.values()):
        results["seeds"] = seed_rows(plans, gt_NxT, m["first_seed"], m["level"])
    return results


def plan_probabilities(saved: predictions.Predictions) -> dict:
    """Top-K SR, the true plan's NLL, the best beam's calibration (its model probability, and the maps of
    CALIBRATIONS fitted on validation, with the one validation chose) and PDPP's probabilistic metrics on the beams
    (weighted at the temperature), with bootstrap intervals over test videos (the table's resamples)."""
    m, a, gt_NxT = saved.meta, saved.arrays, saved.true_actions
    beams, log_prob = a["beam_actions"], a["beam_log_prob"]
    correct_N = (beams[:, 0] == gt_NxT).all(-1)
    weights = metrics.beam_probabilities(log_prob, m["calibration"]["temperature"])
    confidence = {"model": np.exp(log_prob[:, 0]), "calibrated": weights[:, 0]}
    if "platt" in m["calibration"]:  # absent from the predictions of versions before it
        confidence["platt"] = CALIBRATIONS["platt"][1](log_prob, m["calibration"]["platt"])
    per_sample = {
        "top_k_sr": metrics.top_k_success(beams, gt_NxT, np.isfinite(log_prob)).astype(float),
        "true_plan_nll": -a["true_log_prob"].astype(np.float64),
        **metrics.plan_distribution(beams, weights, gt_NxT, m["num_actions"]),
    }
    indices = metrics.resample_indices(
        len(gt_NxT), groups=saved.video, num_resamples=m["num_resamples"], seed=m["seed"]
    )
    out = {**m["calibration"], "greedy_sr_of_the_beams": float(correct_N.mean())}
    for key, values in per_sample.items():
        out[key] = float(values.mean())
        out[f"{key}_interval"] = metrics.interval(np.array([values[i].mean() for i in indices]), m["level"])
    for key, conf in confidence.items():
        out[f"ece_{key}"] = metrics.expected_calibration_error(conf, correct_N)
        resampled = [metrics.expected_calibration_error(conf[i], correct_N[i]) for i in indices]
        out[f"ece_{key}_interval"] = metrics.interval(np.array(resampled), m["level"])
        bins = metrics.calibration_bins(conf, correct_N)
        out[f"reliability_{key}"] = {k: [None if x != x else x for x in v.tolist()] for k, v in bins.items()}
    return out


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
