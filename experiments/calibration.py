"""Which map makes the best beam's probability calibrated, chosen on validation. For each run: PlaTe's beams on the
validation windows (the seeds' ensemble with several seeds, at the beam size evaluate.py used); each map fitted on
a random half of the validation videos and its ECE measured on the other half, over many halvings (as evaluate.py
chooses between its two maps, feature_worlds.CALIBRATIONS), paired against the beams' share at a fitted temperature
(evaluate.py's "calibrated"); then each map fitted on all of validation and its ECE on the test beams that
evaluate.py saved, with a bootstrap interval over test videos.

    python -m experiments.calibration --runs real_annotations_t4=workdirs/ra_t4_s5 synthetic_t3=workdirs/... ...

Each run is a workdir trained with train.py and evaluated with evaluate.py (its config is read from config.json).
Writes experiments/results/calibration.{json,md}, keeping the rows of worlds not given this time.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from experiments import main_over_runs
from plate_jax import metrics, planning
from plate_jax.data import load_datasets
from plate_jax.evaluation import predictions, restore, trained
from plate_jax.evaluation.feature_worlds import CALIBRATION_HALVINGS, CALIBRATIONS
from plate_jax.models import make_model
from plate_jax.workdir import recorded_config

BASELINE = "share, temperature"


def with_outside_mass(log_prob_NxK):
    """The beams and one more item: the model's probability outside them, 1 - sum of the beams'."""
    outside = np.log(np.clip(1 - np.exp(log_prob_NxK).sum(1, keepdims=True), 1e-12, None))
    return np.concatenate([log_prob_NxK, outside], 1)


# name: (fit(log_prob_NxK, correct_N) -> parameters, confidence(log_prob_NxK, parameters) -> [N]); evaluate.py's two
# maps (CALIBRATIONS) and three others
MAPS = {
    "model probability": (lambda lp, c: (), lambda lp, p: np.exp(lp[:, 0])),
    BASELINE: CALIBRATIONS["temperature"],
    "share with the outside mass, temperature": (
        lambda lp, c: CALIBRATIONS["temperature"][0](with_outside_mass(lp), c),
        lambda lp, p: CALIBRATIONS["temperature"][1](with_outside_mass(lp), p),
    ),
    "Platt on the model probability": (
        lambda lp, c: metrics.fit_platt(np.exp(lp[:, 0]), c),
        lambda lp, p: metrics.platt_scale(np.exp(lp[:, 0]), *p),
    ),
    "Platt on the share (evaluate.py's Platt)": CALIBRATIONS["platt"],
}


def validation_beams(workdir: Path, beam_size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The log-probabilities [N, K] of the beams on validation, whether the best is right [N], and the videos [N]."""
    config = recorded_config(workdir)
    data = load_datasets(config.data)
    model = make_model(config, data.train.num_actions)
    plate = trained(model, restore(config, model, data, workdir, "best"))
    planner, variables = plate.ensemble if len(plate.seeds) > 1 else (plate.model, plate.seeds[0])
    beams = planning.plan_set(
        planner, variables, data.val, batch_size=config.train.eval_batch_size, beam_size=beam_size, beams=True
    )
    return beams.log_prob, (beams.actions[:, 0] == data.val.actions).all(-1), data.val.video


def row(workdir: Path) -> dict:
    saved = predictions.read(workdir / "predictions.npz")
    m = saved.meta
    val_lp, val_correct, val_video = validation_beams(workdir, m["beam_size"])
    halved = {
        name: metrics.held_out_ece(
            fit, confidence, val_lp, val_correct, val_video, halvings=CALIBRATION_HALVINGS, seed=m["seed"]
        )
        for name, (fit, confidence) in MAPS.items()
    }
    test_lp = saved.arrays["beam_log_prob"]
    test_correct = (saved.arrays["beam_actions"][:, 0] == saved.true_actions).all(-1)
    indices = metrics.resample_indices(
        len(test_correct), groups=saved.video, num_resamples=m["num_resamples"], seed=m["seed"]
    )
    out = {"validation_windows": len(val_correct), "validation_sr_of_the_beams": float(val_correct.mean()),
           "test_sr_of_the_beams": float(test_correct.mean()), "maps": {}}  # fmt: skip
    for name, (fit, confidence) in MAPS.items():
        params = fit(val_lp, val_correct)
        conf = confidence(test_lp, params)
        paired = halved[name] - halved[BASELINE]
        out["maps"][name] = {
            "parameters": [float(p) for p in params],
            "validation_ece": float(np.mean(halved[name])),
            "validation_minus_baseline": float(paired.mean()),
            "validation_minus_baseline_interval": metrics.interval(paired, m["level"]),
            "test_ece": metrics.expected_calibration_error(conf, test_correct),
            "test_ece_interval": metrics.interval(
                np.array([metrics.expected_calibration_error(conf[i], test_correct[i]) for i in indices]), m["level"]
            ),
        }
    return out


def markdown(rows: dict) -> str:
    lines = [
        "ECE % of the best beam's probability under each calibration map. Validation: fitted on half of the "
        f"validation videos, measured on the other half, the mean over {CALIBRATION_HALVINGS} random halvings (both "
        f"ways), and its paired difference from '{BASELINE}' [the 2.5-97.5 % range over the halvings]. Test: "
        "fitted on all of validation [95% bootstrap interval over test videos]. (chosen): of evaluate.py's two maps, "
        "the one with the lower validation ECE, which evaluate.py names as chosen.",
        "",
        "| world | map | parameters | validation ECE % | minus the baseline | test ECE % |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    evaluates = (BASELINE, "Platt on the share (evaluate.py's Platt)")
    for world, r in rows.items():
        chosen = min(evaluates, key=lambda name: r["maps"][name]["validation_ece"])  # as evaluate.py chooses
        for name, x in r["maps"].items():
            low, high = x["validation_minus_baseline_interval"]
            t_low, t_high = x["test_ece_interval"]
            params = ", ".join(f"{p:.3g}" for p in x["parameters"]) or "-"
            name += " (chosen)" if name == chosen else ""
            lines.append(
                f"| {world} | {name} | {params} | {100 * x['validation_ece']:.2f} | "
                f"{100 * x['validation_minus_baseline']:+.2f} [{100 * low:+.2f}, {100 * high:+.2f}] | "
                f"{100 * x['test_ece']:.2f} [{100 * t_low:.2f}, {100 * t_high:.2f}] |"
            )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main_over_runs(__doc__, "calibration", row, markdown)
