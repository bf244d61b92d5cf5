"""Decoding beyond the paper, per world, from the predictions that evaluate.py saved (no model is run again): the
task classifier and task-aware search against the best task-blind search, Viterbi on the MLP read-out, and the
plan-level probabilities of PlaTe's beams, with the paired intervals evaluate.py computed.

    python -m experiments.decoding --runs synthetic_t3=workdirs/synthetic_t3 real_annotations_t3=workdirs/... ...

Each run is a workdir trained and evaluated with its configs/<world>.py (python train.py ...; python evaluate.py
...). Writes experiments/results/decoding.{json,md}, keeping the rows of worlds not given this time.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from experiments import main_over_runs
from plate_jax import metrics
from plate_jax.evaluation import predictions
from plate_jax.evaluation.feature_worlds import MLP, RIDGE, VITERBI

STEP_PLANNERS = ("PlaTe, greedy", RIDGE)  # where their plans go wrong


def outside_the_task(saved: predictions.Predictions, name: str) -> float:
    """The share of a planner's plans with an action that no test plan of the window's true task holds: what a
    task constraint could remove."""
    v, c = saved.meta["num_actions"], int(saved.true_task.max()) + 1
    allowed = np.zeros((c, v), bool)
    allowed[np.repeat(saved.true_task, saved.true_actions.shape[1]), saved.true_actions.ravel()] = True
    plans = saved.plans[name].reshape(-1, *saved.true_actions.shape)
    return float(np.mean([(~allowed[saved.true_task[:, None], p]).any(1).mean() for p in plans]))


def row(workdir: Path) -> dict:
    results = json.loads((workdir / "results.json").read_text())
    saved = predictions.read(workdir / "predictions.npz")
    methods = {r["method"]: r for r in results["methods"]}
    pairs = {(c["method"], c["baseline"]): c for c in results["comparisons"]}
    k, headline = saved.meta["beam_size"], saved.meta["headline"]
    blind = [f"PlaTe, beam {k}", headline, f"PlaTe, beam {k} + prior"]
    best_blind = max(blind, key=lambda name: methods[name]["sr"])  # the best on test: the strictest comparison
    aware = [name for name in methods if "task-aware" in name]
    p = results["plan_probabilities"]
    out = {
        "greedy_sr": methods["PlaTe, greedy"]["sr"],
        "best_task_blind": best_blind,
        "best_task_blind_sr": methods[best_blind]["sr"],
        "task_accuracy": results["task_classifier"]["test_accuracy"],
        "greedy_plans_outside_the_task": outside_the_task(saved, "PlaTe, greedy"),
        "task_aware": {
            name: {
                "sr": methods[name]["sr"],
                "minus_best_blind": pairs[(name, best_blind)]["sr"],
                "interval": pairs[(name, best_blind)]["sr_interval"],
            }
            for name in aware
        },
        "mlp_sr": methods[MLP]["sr"],
        "viterbi_sr": methods[VITERBI]["sr"],
        "viterbi_minus_mlp": pairs[(VITERBI, MLP)]["sr"],
        "viterbi_minus_mlp_interval": pairs[(VITERBI, MLP)]["sr_interval"],
        "viterbi_beam_agrees": next(v for key, v in results["viterbi"].items() if key.endswith("_agrees")),
        "plan_probabilities": {key: value for key, value in p.items() if not key.startswith("reliability")},
    }
    out["top_k_over_greedy"] = p["top_k_sr"] / max(out["greedy_sr"], 1e-9)
    out["step_accuracy"] = {
        name: metrics.step_accuracy(saved.plans[name], saved.true_actions) for name in STEP_PLANNERS
    }
    return out


def pct(x) -> str:
    return f"{100 * x:.1f}"


def interval(pair, signed=True) -> str:
    f = "{:+.1f}" if signed else "{:.1f}"
    return "[" + ", ".join(f.format(100 * v) for v in pair) + "]"


def table(intro: str, head: list[str], body: list[list[str]]) -> list[str]:
    """A markdown table after an empty line and its one-line introduction."""
    rows = ["| " + " | ".join(cells) + " |" for cells in [head, *body]]
    return ["", intro, "", rows[0], "|" + " --- |" * len(head), *rows[1:]]


def markdown(rows: dict) -> str:
    task_rows, viterbi_rows, probability_rows, step_rows = [], [], [], []
    for world, r in rows.items():
        aware = [f"{pct(t['sr'])} ({100 * t['minus_best_blind']:+.1f} {interval(t['interval'])})"
                 for t in r["task_aware"].values()]  # fmt: skip
        blind = f"{pct(r['best_task_blind_sr'])} ({r['best_task_blind']})"
        outside = pct(r["greedy_plans_outside_the_task"])
        task_rows.append([world, pct(r["greedy_sr"]), blind, pct(r["task_accuracy"]), outside, *aware])
        difference = f"{100 * r['viterbi_minus_mlp']:+.1f} {interval(r['viterbi_minus_mlp_interval'])}"
        agree = f"{pct(r['viterbi_beam_agrees'])} %"
        viterbi_rows.append([world, pct(r["mlp_sr"]), pct(r["viterbi_sr"]), difference, agree])
        p = r["plan_probabilities"]
        probability_rows.append([
            world,
            f"{pct(p['top_k_sr'])} {interval(p['top_k_sr_interval'], False)}",
            f"{r['top_k_over_greedy']:.2f}x",
            f"{p['true_plan_nll']:.2f}",
            f"{pct(p['ece_model'])} {interval(p['ece_model_interval'], False)}",
            f"{pct(p['ece_calibrated'])} {interval(p['ece_calibrated_interval'], False)} ({p['temperature']:.3g})",
            pct(p["mode_precision"]),
            pct(p["mode_recall"]),
            f"{p['kl']:.2f}",
            f"{p['nll']:.2f}",
        ])  # fmt: skip
        for name in STEP_PLANNERS if "step_accuracy" in r else ():  # rows written before it was measured have none
            steps = r["step_accuracy"][name]
            step_rows.append([world, name, " / ".join(pct(a) for a in steps["per_step"]),
                              f"{pct(steps['last_after_right'])} / {pct(steps['last_after_wrong'])}"])  # fmt: skip
    lines = table(
        "Task-aware search: test SR %, and the paired difference against the best task-blind PlaTe search on test, "
        "points [95% interval]:",
        ["world", "greedy", "best task-blind", "task classifier accuracy %", "greedy plans outside the true task %",
         "top 1 task", "top 3 tasks"],
        task_rows,
    )  # fmt: skip
    lines += table(
        "Viterbi on the MLP read-out's per-position log-probabilities with the transition prior (test SR %):",
        ["world", "MLP read-out", "+ prior, Viterbi", "difference [95%]", "beam search finds the Viterbi plan"],
        viterbi_rows,
    )
    lines += table(
        "Plan-level probabilities of PlaTe's 10 beams (no prior) [95% interval]: top-10 SR and its ratio to greedy "
        "SR, the true plan's NLL (nats), the ECE of the best beam's probability (the model's; calibrated: its share "
        "of the beams at the temperature t fitted on validation), and PDPP's metrics on the beams:",
        ["world", "top-10 SR %", "/ greedy", "true plan NLL", "ECE %, model", "ECE %, calibrated (t)",
         "mode precision %", "mode recall %", "KL", "NLL"],
        probability_rows,
    )  # fmt: skip
    lines += table(
        "Where the plans go wrong: test accuracy % of each step, and of the last step after a right / a wrong step "
        "before it (PlaTe: the seeds' mean):",
        ["world", "planner", "steps 1..T", "last step, after a right / a wrong step before"],
        step_rows,
    )
    return "\n".join(lines[1:]) + "\n"


if __name__ == "__main__":
    main_over_runs(__doc__, "decoding", row, markdown)
