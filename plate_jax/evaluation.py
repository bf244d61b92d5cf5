"""evaluate(config, workdir): every planner on the test split with bootstrap intervals -> results.json, results.md.

PlaTe is planned at each beam size, with the paper's discrepancy constraint and with a transition prior (their
settings chosen on validation SR at the largest beam, never on test), beside the baselines: DDN (trained by the same
loop into WORKDIR/ddn), retrieval, the most frequent training T-gram, and random. Intervals come from a bootstrap
over test videos; comparisons are paired (the same resamples for both planners).
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np

from plate_jax import baselines, figures, metrics, planning
from plate_jax.checkpointing import Checkpoints
from plate_jax.data import load_datasets, ur5
from plate_jax.data.pipeline import PlanningSet
from plate_jax.envs import closed_loop, reacher
from plate_jax.training import TrainState, create_train_state, make_model, train_and_evaluate

LABELS = {"sr": "SR %", "accuracy": "accuracy %", "miou": "mIoU % (per sample)"}


def check_workdir(config: ml_collections.ConfigDict, workdir: Path) -> None:
    """The workdir exists and was trained with this config's model (the checkpoint's shapes)."""
    path = workdir / "config.json"
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: {workdir} holds no training run (train first with train.py)")
    saved = json.loads(path.read_text())
    current = json.loads(config.to_json())
    fields = [("model", key) for key in current["model"]] + [("data", "horizon")]
    differ = [f"config.{a}.{b}={current[a][b]!r} but {path} has {saved[a].get(b)!r}" for a, b in fields
              if saved[a].get(b) != current[a][b]]  # fmt: skip
    if differ:
        raise ValueError("the config does not match the checkpoint's model: " + "; ".join(differ))


def restore(config, model, data: PlanningSet, workdir: Path, checkpoint: str | int) -> tuple[TrainState, int]:
    """The train state of `checkpoint` ('best', 'latest' or a step) in workdir, and its step."""
    check_workdir(config, workdir)
    target = create_train_state(config, model, data.obs_shape, data.obs.dtype, jax.random.key(0))
    checkpoints = Checkpoints(workdir / "checkpoints", keep=config.train.keep_checkpoints)
    try:
        state = checkpoints.restore(checkpoint, target)
    finally:
        checkpoints.close()
    return state, int(state.step)


def train_ddn(config: ml_collections.ConfigDict, workdir: Path) -> tuple[baselines.DDN, dict, int]:
    """The DDN baseline on the same data, trained (or resumed) by train_and_evaluate into workdir."""
    ddn_config = ml_collections.ConfigDict(config.to_dict())
    ddn_config.model.kind = "ddn"
    ddn_config.eval.ddn = False
    if not (workdir / "train_results.json").exists():
        print(f"training the DDN baseline into {workdir}")
        train_and_evaluate(ddn_config, workdir)
    data = load_datasets(ddn_config.data)
    model = make_model(ddn_config, data.train.num_actions)
    state, step = restore(ddn_config, model, data.train, workdir, "best")
    return model, {"params": state.params}, step


def evaluate(config: ml_collections.ConfigDict, workdir: str | Path, checkpoint: str | int = "best") -> dict:
    workdir = Path(workdir)
    check_workdir(config, workdir)  # before the data load, which can take a minute
    data = load_datasets(config.data)
    train, val, test = data.train, data.val, data.test
    model = make_model(config, train.num_actions)
    state, step = restore(config, model, train, workdir, checkpoint)
    if config.data.source == "ur5":
        return evaluate_reaching(config, workdir, train, model, {"params": state.params}, step)
    e, params = config.eval, {"params": state.params}
    run = lambda m, p, d, **options: planning.plan_set(m, p, d, batch_size=config.train.eval_batch_size, **options)  # noqa: E731
    prior = jnp.asarray(planning.transition_log_prior(train.actions, train.num_actions))
    k = max(e.beam_sizes)

    def val_sr(**options) -> float:
        return metrics.plan_metrics(run(model, params, val, beam_size=k, **options), val.actions)["sr"]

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
        plans[name] = run(model, params, test, beam_size=size)
        plans[f"{name} + prior"] = run(model, params, test, beam_size=size, **with_prior)
    plans[headline] = run(model, params, test, beam_size=k, max_discrepancy=bound)
    plans[f"{headline} + prior"] = run(model, params, test, beam_size=k, max_discrepancy=bound, **with_prior)
    comparisons = [
        (headline, "PlaTe, greedy"),
        (f"PlaTe, beam {k}", "PlaTe, greedy"),
        (headline, f"PlaTe, beam {k}"),
        (f"PlaTe, beam {k} + prior", f"PlaTe, beam {k}"),
        (f"PlaTe, beam {k} + prior", "PlaTe, greedy"),
    ]
    ddn_step = None
    if e.ddn:
        ddn_model, ddn_params, ddn_step = train_ddn(config, workdir / "ddn")
        plans["DDN, greedy"] = run(ddn_model, ddn_params, test, beam_size=1)
        plans[f"DDN, beam {k}"] = run(ddn_model, ddn_params, test, beam_size=k)
        comparisons += [(headline, f"DDN, beam {k}"), ("PlaTe, greedy", "DDN, greedy")]
    plans["Retrieval (RB)"] = baselines.retrieval_plans(train, test)
    plans["Most frequent T-gram"] = baselines.most_frequent_plans(train, test)
    plans["Most frequent T-gram of the true task (oracle)"] = baselines.most_frequent_plans(train, test, by_task=True)
    plans["Random"] = baselines.random_plans(train, test, seed=config.seed)

    indices = metrics.resample_indices(len(test), groups=test.video, num_resamples=e.num_resamples, seed=config.seed)
    batch = e.miou_batch_size
    points = {name: metrics.plan_metrics(pred, test.actions, batch_size=batch) for name, pred in plans.items()}
    samples = {
        name: metrics.bootstrap(pred, test.actions, indices, batch_size=batch, seed=config.seed)
        for name, pred in plans.items()
    }
    methods, differences = [], []
    for name in plans:
        row = {"method": name}
        for key in metrics.METRICS:
            row[key], row[f"{key}_interval"] = points[name][key], metrics.interval(samples[name][key], e.level)
        if name.startswith("PlaTe"):
            row["differs_from_greedy"] = float(np.mean((plans[name] != plans["PlaTe, greedy"]).any(1)))
        methods.append(row)
    for a, b in comparisons:
        row = {"method": a, "baseline": b}
        for key in metrics.METRICS:
            row[key] = points[a][key] - points[b][key]
            row[f"{key}_interval"] = metrics.interval(samples[a][key] - samples[b][key], e.level)
        differences.append(row)

    results = {
        "checkpoint": {"which": checkpoint, "step": step, "ddn_best_step": ddn_step},
        "horizon": test.horizon,
        "test_windows": len(test),
        "test_videos": len(np.unique(test.video)),
        "miou_batch_size": batch,
        "level": e.level,
        "num_resamples": e.num_resamples,
        "chosen_on_validation": {"beam_size": k, "prior_weight": weight, "max_discrepancy": bound},
        "validation_sr": {
            key: value if key == "none" else [[x, sr] for x, sr in value.items()] for key, value in sweep.items()
        },
        "methods": methods,
        "comparisons": differences,
    }
    _write(workdir, results, results_markdown(results))
    _print_figures(figures.write_all(workdir, test, plans[headline], headline, e.num_examples))
    return results


def evaluate_reaching(config, workdir: Path, train: PlanningSet, model, params, step: int) -> dict:
    """Table II: success in closed loop on the evaluation episodes, under training and held-out appearances."""
    e, horizon = config.eval, config.data.horizon
    env, setup = reacher.ReacherConfig(**config.data.reacher), ur5.UR5Config(**config.data.ur5)
    k = max(e.beam_sizes)
    planners = {
        "PlaTe, greedy": (closed_loop.BeamPlanner(model, 1), params, False),
        f"PlaTe, beam {k}": (closed_loop.BeamPlanner(model, k), params, False),
        f"PlaTe, beam {k}, replanning after each step": (closed_loop.BeamPlanner(model, k), params, True),
    }
    ddn_step = None
    if e.ddn:
        ddn_model, ddn_params, ddn_step = train_ddn(config, workdir / "ddn")
        planners[f"DDN, beam {k}"] = (closed_loop.BeamPlanner(ddn_model, k), ddn_params, False)
        planners[f"DDN, beam {k}, replanning after each step"] = (
            closed_loop.BeamPlanner(ddn_model, k),
            ddn_params,
            True,
        )
    planners["Retrieval (RB)"] = (closed_loop.RetrievalPlanner(), (train.obs[:, [0, -1]], train.actions), False)
    planners["Random"] = (closed_loop.RandomPlanner(), jax.random.key(config.seed), False)
    planners["All None"] = (closed_loop.NonePlanner(), None, False)

    run_key = jax.random.fold_in(jax.random.key(config.seed), 7)  # the same images and noise for every planner
    indices = metrics.resample_indices(setup.num_test_episodes, num_resamples=e.num_resamples, seed=config.seed)
    exact_random = f"Random, expected over all {len(reacher.ACTIONS)}^T plans (no execution noise)"
    rows = {name: {"method": name} for name in [*planners, exact_random, "Expert (true state)"]}
    shown = {}
    for appearance_set in ("training", "held_out"):
        episodes, appearances = ur5.evaluation_setup(setup, env, horizon, held_out=appearance_set == "held_out")
        outcomes = {
            name: closed_loop.run(
                env, planner, p, episodes, appearances, run_key, horizon=horizon, size=setup.image_size, replan=replan
            )
            for name, (planner, p, replan) in planners.items()
        }
        outcomes[exact_random] = (None, None, closed_loop.random_success(env, episodes, horizon=horizon))
        outcomes["Expert (true state)"] = closed_loop.expert(env, episodes, run_key, horizon=horizon)
        for name, (_, _, success) in outcomes.items():
            success = np.asarray(success, np.float64)
            rows[name][appearance_set] = float(success.mean())
            resampled = np.array([success[i].mean() for i in indices])
            rows[name][f"{appearance_set}_interval"] = metrics.interval(resampled, e.level)
        shown[appearance_set] = (episodes, appearances, outcomes[f"PlaTe, beam {k}"][1])
    results = {
        "checkpoint": {"step": step, "ddn_best_step": ddn_step},
        "horizon": horizon,
        "episodes": setup.num_test_episodes,
        "success_radius": env.success_radius,
        "level": e.level,
        "methods": list(rows.values()),
    }
    _write(workdir, results, reaching_markdown(results))
    episodes, appearances, positions = shown["training"]
    _print_figures(figures.write_reaching(workdir, episodes, appearances, positions, setup.image_size, e.num_examples))
    return results


def _write(workdir: Path, results: dict, table: str) -> None:
    """WORKDIR/results.json and results.md, and the table printed."""
    (workdir / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (workdir / "results.md").write_text(table)
    print(table)


def _print_figures(paths: list[Path]) -> None:
    if paths:
        print("figures: " + ", ".join(str(path) for path in paths))


def reaching_markdown(results: dict) -> str:
    level = round(100 * results["level"])
    lines = [
        f"Closed loop, {results['episodes']} episodes, success: the fingertip ends within "
        f"{100 * results['success_radius']:.0f} cm of the block. Each cell: success % [{level}% bootstrap interval].",
        "",
        "| method | T | success %, training appearances | success %, held-out appearances |",
        "| --- | --- | --- | --- |",
    ]
    for row in results["methods"]:
        cells = [_cell(row, key) for key in ("training", "held_out")]
        lines.append(f"| {row['method']} | {results['horizon']} | {cells[0]} | {cells[1]} |")
    return "\n".join(lines) + "\n"


def _cell(row: dict, key: str, signed: bool = False) -> str:
    low, high = row[f"{key}_interval"]
    fmt = "{:+.2f}" if signed else "{:.2f}"
    return f"{fmt.format(100 * row[key])} [{fmt.format(100 * low)}, {fmt.format(100 * high)}]"


def _sweep(validation_sr: dict) -> str:
    weights = ", ".join(f"{w}: {100 * sr:.2f}" for w, sr in validation_sr["prior_weight"])
    bounds = ", ".join(f"{d}: {100 * sr:.2f}" for d, sr in validation_sr["max_discrepancy"])
    return f"plain {100 * validation_sr['none']:.2f}; by prior weight {weights}; by discrepancy bound {bounds}"


def results_markdown(results: dict) -> str:
    t, batch, level = results["horizon"], results["miou_batch_size"], round(100 * results["level"])
    chosen = results["chosen_on_validation"]
    head = [*LABELS.values(), f"mIoU % (per batch of {batch})"]
    lines = [
        f"Test split: {results['test_windows']} windows of {results['test_videos']} videos, checkpoint step "
        f"{results['checkpoint']['step']}. Each cell: value [{level}% bootstrap interval; resampling test videos, and",
        "batches for the per-batch mIoU].",
        f"Chosen on validation SR at beam {chosen['beam_size']}: prior weight {chosen['prior_weight']}, "
        f"discrepancy bound {chosen['max_discrepancy']} nats. Validation SR % at beam {chosen['beam_size']}: "
        f"{_sweep(results['validation_sr'])}.",
        "",
        "| method | T | " + " | ".join(head) + " |",
        "| --- | --- | " + " | ".join("---" for _ in head) + " |",
    ]
    for row in results["methods"]:
        lines.append(f"| {row['method']} | {t} | " + " | ".join(_cell(row, key) for key in metrics.METRICS) + " |")
    lines += ["", "Paired differences (percentage points):", "", "| method | minus | " + " | ".join(head) + " |",
              "| --- | --- | " + " | ".join("---" for _ in head) + " |"]  # fmt: skip
    for row in results["comparisons"]:
        cells = " | ".join(_cell(row, key, signed=True) for key in metrics.METRICS)
        lines.append(f"| {row['method']} | {row['baseline']} | {cells} |")
    return "\n".join(lines) + "\n"
