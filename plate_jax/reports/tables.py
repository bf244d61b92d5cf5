"""Markdown tables of the results files: train_results.json (training_table), Table I and Table II (results.json)."""

from __future__ import annotations

import json
from pathlib import Path

from plate_jax import metrics
from plate_jax.reports import checkpoint_suffix

LABELS = {"sr": "SR %", "accuracy": "accuracy %", "miou": "mIoU % (per sample)"}
SELECTED_ON = {"sr": "SR", "accuracy": "accuracy", "miou": "mIoU", "open_loop_success": "open-loop success"}


def training_table(results: dict, horizon: int) -> str:
    """Greedy validation and test metrics of the best checkpoint (train_results.json), as train.py prints them."""
    lines = [
        f"greedy planning, best checkpoint (step {results['best_step']}, selected on validation "
        f"{SELECTED_ON[results['selected_on']]}):",
        "| split | T | SR % | accuracy % | mIoU % (per sample) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for split in ("val", "test"):
        sr, acc, miou = (100 * results[split][key] for key in ("sr", "accuracy", "miou"))
        lines.append(f"| {split} | {horizon} | {sr:.2f} | {acc:.2f} | {miou:.2f} |")
    return "\n".join(lines)


def write(workdir: Path, results: dict, table: str, checkpoint: str | int) -> None:
    """WORKDIR/results.json and results.md (named by checkpoint_suffix), and the table printed."""
    suffix = checkpoint_suffix(checkpoint)
    (workdir / f"results{suffix}.json").write_text(json.dumps(results, indent=2) + "\n")
    (workdir / f"results{suffix}.md").write_text(table)
    print(table)


def table_ii(results: dict) -> str:
    """Table II (closed-loop reaching) of evaluation.reaching's results.json."""
    level = round(100 * results["level"])
    lines = [
        f"Closed loop, {results['episodes']} episodes, success: the fingertip ends within "
        f"{100 * results['success_radius']:.0f} cm of the block. Each cell: success % [{level}% bootstrap interval].",
        "",
        "| method | T | success %, training appearances | success %, held-out appearances |",
        "| --- | --- | --- | --- |",
    ]
    for row in results["methods"]:
        cells = [interval_cell(row, key) for key in ("training", "held_out")]
        lines.append(f"| {row['method']} | {results['horizon']} | {cells[0]} | {cells[1]} |")
    if results.get("comparisons"):  # absent from results.json files written before stop 45
        lines += [
            "",
            "Paired differences on the same episodes (percentage points):",
            "",
            "| method | minus | training appearances | held-out appearances |",
            "| --- | --- | --- | --- |",
        ]
        for row in results["comparisons"]:
            cells = [interval_cell(row, key, True) for key in ("training", "held_out")]
            lines.append(f"| {row['method']} | {row['baseline']} | {cells[0]} | {cells[1]} |")
    if "seeds" in results:
        lines += seed_table(results["seeds"], level, "success %", {"training": "training", "held-out": "held_out"})
    return "\n".join(lines) + "\n"


def seed_table(seeds: dict, level: int, measure: str, columns: dict[str, str] | None = None) -> list[str]:
    """Each seed's measure and the seeds' mean [Student-t interval across seeds], a row per planner (and per
    {label: key} of columns, under an "appearances" column; None: the key "sr" alone)."""
    ids = [seed["seed"] for seed in next(iter(seeds.values()))["per_seed"]]
    head = ["method", *(["appearances"] if columns else []), *(f"seed {s}" for s in ids), "mean"]
    lines = ["", f"Each seed's {measure}, and the seeds' mean [{level}% Student-t interval across seeds]:", "",
             "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]  # fmt: skip
    for name, entry in seeds.items():
        for label, key in (columns or {None: "sr"}).items():
            cells = [f"{100 * seed[key]:.2f}" for seed in entry["per_seed"]]
            low, high = entry[key]["interval"]
            mean = f"{100 * entry[key]['mean']:.2f} [{100 * low:.2f}, {100 * high:.2f}]"
            lines.append("| " + " | ".join([name, *([label] if columns else []), *cells, mean]) + " |")
    return lines


def interval_cell(row: dict, key: str, signed: bool = False) -> str:
    """row[key] and its interval in percent, "12.34 [10.00, 14.56]" (signed: "+1.23 [...]")."""
    low, high = row[f"{key}_interval"]
    fmt = "{:+.2f}" if signed else "{:.2f}"
    return f"{fmt.format(100 * row[key])} [{fmt.format(100 * low)}, {fmt.format(100 * high)}]"


def _sweep(validation_sr: dict) -> str:
    weights = ", ".join(f"{w}: {100 * sr:.2f}" for w, sr in validation_sr["prior_weight"])
    bounds = ", ".join(f"{d}: {100 * sr:.2f}" for d, sr in validation_sr["max_discrepancy"])
    return f"plain {100 * validation_sr['none']:.2f}; by prior weight {weights}; by discrepancy bound {bounds}"


def table_i(results: dict) -> str:
    """Table I (planning on feature worlds) of evaluation.feature_worlds's results.json, with the paired differences."""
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
        cells = " | ".join(interval_cell(row, key) for key in metrics.METRICS)
        lines.append(f"| {row['method']} | {t} | {cells} |")
    lines += ["", "Paired differences (percentage points):", "", "| method | minus | " + " | ".join(head) + " |",
              "| --- | --- | " + " | ".join("---" for _ in head) + " |"]  # fmt: skip
    for row in results["comparisons"]:
        cells = " | ".join(interval_cell(row, key, signed=True) for key in metrics.METRICS)
        lines.append(f"| {row['method']} | {row['baseline']} | {cells} |")
    if "readouts" in results:
        ridge, mlp = results["readouts"]["ridge"], results["readouts"]["mlp"]
        lines += ["", f"Read-outs, chosen on validation SR: ridge penalty alpha = {ridge['alpha']} (lambda = alpha N); "
                  f"MLP stopped at epoch {mlp['best_epoch']} of {mlp['epochs']}."]  # fmt: skip
    if "viterbi" in results:
        v = results["viterbi"]
        agree = next(value for key, value in v.items() if key.endswith("_agrees"))
        lines += ["", f"Viterbi on the MLP read-out's log-probabilities with the prior at weight {v['prior_weight']} "
                  f"(chosen on validation SR): exact; beam search on the same scores finds the same plan on "
                  f"{100 * agree:.1f} % of the test windows."]  # fmt: skip
    if "task_classifier" in results:
        c = results["task_classifier"]
        chosen = ", ".join(f"top {m}: {100 * sr:.2f}" for m, sr in c["validation_sr"])
        lines += ["", f"Task classifier (ridge on (o_1, o_g), alpha = {c['alpha']}, softmax temperature "
                  f"{c['temperature']:.3g}, both chosen on validation): test accuracy "
                  f"{100 * c['test_accuracy']:.2f} %. "
                  f"Validation SR % of task-aware search: {chosen}."]  # fmt: skip
    if "plan_probabilities" in results:
        lines += ["", plan_probability_table(results["plan_probabilities"], level)]
    if "seeds" in results:
        lines += seed_table(results["seeds"], level, "test SR %")
    return "\n".join(lines) + "\n"


def plan_probability_table(p: dict, level: int) -> str:
    """The plan-level probabilities of PlaTe's beams (feature_worlds.plan_probabilities)."""

    def cell(key, scale=100.0, digits=2):
        low, high = p[f"{key}_interval"]
        return f"{scale * p[key]:.{digits}f} [{scale * low:.{digits}f}, {scale * high:.{digits}f}]"

    planner = "the seeds' ensemble" if p["planner"] == "ensemble" else "PlaTe"
    platt = "platt" in p  # absent from the predictions of versions before it
    platt_cell = f" {cell('ece_platt')} |" if platt else ""
    intro = (f"Plan-level probabilities of {planner} at beam {p['beam_size']} (no prior) [{level}% bootstrap "
             f"interval]. Calibrated: the best beam's probability among the {p['beam_size']} beams renormalised at "
             f"temperature {p['temperature']:.3g} (fitted on validation).")  # fmt: skip
    if platt:
        slope, intercept = p["platt"]
        sign = "-" if intercept < 0 else "+"
        held_out = ", ".join(f"{name} {100 * ece:.2f} %" for name, ece in p["validation_ece"].items())
        intro += (f" Platt: sigmoid({slope:.3g} logit(q) {sign} {abs(intercept):.3g}), q the best beam's share of "
                  f"the beams (fitted on validation). Chosen: {p['chosen']}, the lower ECE on held-out validation "
                  f"videos ({held_out}).")  # fmt: skip
    return "\n".join([
        intro,
        "",
        f"| best beam SR % | top-{p['beam_size']} SR % | true plan NLL (nats) | ECE %, model probability | "
        f"ECE %, calibrated |{' ECE %, Platt |' * platt} mode precision % | mode recall % | KL | NLL (histograms) |",
        "| --- | --- | --- | --- | --- |" + " --- |" * (4 + platt),
        f"| {100 * p['greedy_sr_of_the_beams']:.2f} | {cell('top_k_sr')} | {cell('true_plan_nll', 1.0, 3)} | "
        f"{cell('ece_model')} | {cell('ece_calibrated')} |{platt_cell} {cell('mode_precision')} | "
        f"{cell('mode_recall')} | {cell('kl', 1.0, 3)} | {cell('nll', 1.0, 3)} |",
    ])  # fmt: skip
