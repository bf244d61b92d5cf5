"""evaluate(config, workdir) on a tiny trained run: its rows agree with training's own numbers; errors are clear."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from tiny import assert_matches_golden, tiny_config

from experiments import seed_ensemble
from plate_jax import evaluation, metrics, training
from plate_jax.data import load_datasets
from plate_jax.evaluation import predictions
from plate_jax.workdir import split_record

ROOT = Path(__file__).resolve().parents[1]
EVAL = {
    "eval.beam_sizes": (1, 3),
    "eval.prior_weights": (0.5, 1.0),
    "eval.max_discrepancies": (1.0, 3.0),
    "eval.num_resamples": 200,
    "eval.miou_batch_size": 16,
    "eval.num_examples": 3,
}


@pytest.fixture(scope="module")
def evaluated(cache_dir, tmp_path_factory):
    workdir = tmp_path_factory.mktemp("run")
    config = tiny_config(cache_dir, **EVAL)
    trained = training.train_and_evaluate(config, workdir)
    return config, workdir, trained, evaluation.evaluate(config, workdir)


def test_rows_agree_with_the_training_runs_own_test_metrics(evaluated):
    _, workdir, trained, results = evaluated
    rows = {row["method"]: row for row in results["methods"]}
    ddn = json.loads((workdir / "ddn" / "train_results.json").read_text())  # trained by the same loop
    for name, reference in (("PlaTe, greedy", trained["test"]), ("DDN, greedy", ddn["test"])):
        for key in ("sr", "accuracy", "miou"):
            assert rows[name][key] == pytest.approx(reference[key])
    assert results["checkpoint"]["step"] == trained["best_step"]
    assert {"PlaTe, beam 3", "PlaTe, beam 3 + prior", "DDN, beam 3", "Retrieval (RB)", "Random"} <= set(rows)
    for row in results["methods"]:
        for key in ("sr", "accuracy", "miou", "miou_batch"):
            low, high = row[f"{key}_interval"]
            assert low <= row[key] + 1e-9 and row[key] <= high + 1e-9, (row["method"], key)


def test_table_i_is_the_recorded_one(evaluated):
    """The whole of results.json, every planner, interval and paired difference, as recorded (tests/golden): a
    refactoring that changes a number fails here."""
    assert_matches_golden(evaluated[3], "tiny_table_i")


def test_comparisons_are_differences_of_the_rows(evaluated):
    _, _, _, results = evaluated
    rows = {row["method"]: row for row in results["methods"]}
    assert results["comparisons"]
    for comparison in results["comparisons"]:
        a, b = rows[comparison["method"]], rows[comparison["baseline"]]
        for key in ("sr", "accuracy", "miou", "miou_batch"):
            assert comparison[key] == pytest.approx(a[key] - b[key])


def test_settings_are_chosen_on_validation_and_the_outputs_are_written(evaluated):
    _, workdir, _, results = evaluated
    chosen = results["chosen_on_validation"]
    assert chosen["beam_size"] == 3 and chosen["prior_weight"] in (0.5, 1.0) and chosen["max_discrepancy"] in (1.0, 3.0)
    table = (workdir / "results.md").read_text()
    assert f"| PlaTe, beam 3, discrepancy <= {chosen['max_discrepancy']} | 3 |" in table
    assert "per batch of 16" in table
    assert json.loads((workdir / "results.json").read_text()) == json.loads(json.dumps(results))
    for name in ("training_curves.png", "plans.png"):
        assert (workdir / "figures" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_config_that_does_not_match_the_checkpoint_is_refused(evaluated):
    config, workdir, _, _ = evaluated
    with pytest.raises(ValueError, match=r"config.model.plate.num_layers=3 but .*config.json has 2"):
        evaluation.evaluate(tiny_config(config.data.cache_dir, **EVAL, **{"model.plate.num_layers": 3}), workdir)
    # a different world has another vocabulary: the action head's shape differs
    other = tiny_config(config.data.cache_dir, **EVAL, **{"data.world.num_actions": 12})
    with pytest.raises(
        ValueError, match=r"does not fit this model: params/action_head/bias: checkpoint \(10,\), model \(12,\)"
    ):
        evaluation.evaluate(other, workdir)


def test_a_data_config_that_changes_the_recorded_split_is_refused(evaluated):
    config, workdir, _, _ = evaluated
    recorded = json.loads((workdir / "split.json").read_text())
    assert recorded == split_record(load_datasets(config.data))
    with pytest.raises(ValueError, match=r"does not give the split .*split.json records: train gains \d+ videos"):
        evaluation.evaluate(tiny_config(config.data.cache_dir, **EVAL, **{"data.split_seed": 7}), workdir)


def test_another_checkpoint_has_its_own_results_files(evaluated):
    config, workdir, _, results = evaluated
    step = json.loads((workdir / "metrics.jsonl").read_text().splitlines()[-1])["step"]  # the latest
    other = evaluation.evaluate(config, workdir, checkpoint=step)
    assert other["checkpoint"] == {**results["checkpoint"], "which": step, "step": step}
    assert json.loads((workdir / f"results_step{step}.json").read_text()) == json.loads(json.dumps(other))
    assert (workdir / f"results_step{step}.md").exists() and (workdir / "figures" / f"plans_step{step}.png").exists()
    assert json.loads((workdir / "results.json").read_text()) == json.loads(json.dumps(results))  # best's, kept


def test_missing_checkpoints_and_workdirs_are_clear_errors(evaluated, tmp_path):
    config, workdir, _, _ = evaluated
    with pytest.raises(FileNotFoundError, match=r"no 7 checkpoint .*steps kept: \["):
        evaluation.evaluate(config, workdir, checkpoint=7)
    command = [sys.executable, "evaluate.py", "--config", "configs/synthetic_t3.py", "--workdir", str(tmp_path / "no")]
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode == 1 and "holds no training run (train first with train.py)" in result.stderr


def test_several_seeds_give_seed_means_a_per_seed_table_and_an_ensemble(cache_dir, tmp_path):
    config = tiny_config(cache_dir, **EVAL, **{"train.num_seeds": 2, "eval.readouts": False})
    trained = training.train_and_evaluate(config, tmp_path)
    results = evaluation.evaluate(config, tmp_path)
    rows = {row["method"]: row for row in results["methods"]}
    seeds = results["seeds"]["PlaTe, greedy"]
    assert [s["seed"] for s in seeds["per_seed"]] == [0, 1]
    assert rows["PlaTe, greedy"]["sr"] == pytest.approx(seeds["sr"]["mean"])
    assert rows["PlaTe, greedy"]["sr"] == pytest.approx(trained["test"]["sr"])  # training's own seed mean
    low, high = seeds["sr"]["interval"]
    assert low <= seeds["sr"]["mean"] <= high
    assert {"PlaTe, ensemble of 2, greedy", "PlaTe, ensemble of 2, beam 3 + prior"} <= set(rows)
    assert "DDN, greedy" in results["seeds"]  # DDN was trained with the same seeds
    assert "| PlaTe, greedy | " in (tmp_path / "results.md").read_text().split("Each seed's test SR")[1]


@pytest.mark.parametrize(("field", "value", "message"), [
    ("eval.beam_sizes", (0,), r"config.eval.beam_sizes: beam_size must be an int >= 1, got 0"),
    ("eval.beam_sizes", (), r"config.eval.beam_sizes must list at least one"),
    ("eval.max_discrepancies", (1.0, -0.5), r"config.eval.max_discrepancies: max_discrepancy must be .* got -0.5"),
    ("eval.prior_weights", (-1.0,), r"config.eval.prior_weights must be numbers >= 0"),
])  # fmt: skip
def test_bad_search_settings_are_refused_before_any_work(cache_dir, tmp_path, field, value, message):
    with pytest.raises(ValueError, match=message):
        evaluation.evaluate(tiny_config(cache_dir, **{field: value}), tmp_path)  # an empty workdir: refused first


def test_rescore_reproduces_results_json_from_the_predictions_alone(evaluated, tmp_path):
    _, workdir, _, results = evaluated
    assert evaluation.rescore(workdir) == json.loads(json.dumps(results))
    with np.load(workdir / "predictions.npz", allow_pickle=False) as saved:  # no pickle inside
        arrays = dict(saved)
    meta = json.loads(str(arrays["meta"]))
    greedy = arrays[f"plan_{meta['planners'].index('PlaTe, greedy'):03d}"]
    assert greedy.shape == arrays["true_actions"].shape and arrays["video_name"].dtype.kind == "U"
    assert arrays["beam_actions"].shape[1:] == (3, greedy.shape[1])
    assert arrays["predicted_task"].shape == arrays["true_task"].shape == greedy[:, 0].shape
    tampered = tmp_path / "run"
    tampered.mkdir()
    (tampered / "results.json").write_text((workdir / "results.json").read_text())
    arrays[f"plan_{meta['planners'].index('PlaTe, greedy'):03d}"] = (greedy + 1) % 10
    np.savez(tampered / "predictions.npz", **arrays)
    with pytest.raises(ValueError, match=r"values differ from .*results.json: results.methods\[0\]"):
        evaluation.rescore(tampered)
    # predictions written before the Platt calibration still score: the same numbers, less Platt's
    arrays[f"plan_{meta['planners'].index('PlaTe, greedy'):03d}"] = greedy
    for key in ("platt", "validation_ece", "chosen"):
        del meta["calibration"][key]
    np.savez(tampered / "predictions.npz", **{**arrays, "meta": np.array(json.dumps(meta))})
    older = json.loads(json.dumps(evaluation.feature_worlds.score(predictions.read(tampered / "predictions.npz"))))
    newer = json.loads(json.dumps(results))["plan_probabilities"]
    platt_keys = {"platt", "ece_platt", "ece_platt_interval", "reliability_platt", "validation_ece", "chosen"}
    assert older["plan_probabilities"] == {key: value for key, value in newer.items() if key not in platt_keys}


def test_plan_level_probabilities_task_aware_search_and_viterbi_are_reported(evaluated):
    _, workdir, _, results = evaluated
    rows = {row["method"]: row for row in results["methods"]}
    p = results["plan_probabilities"]
    assert p["greedy_sr_of_the_beams"] == pytest.approx(rows["PlaTe, beam 3"]["sr"])  # the same search
    assert p["top_k_sr"] >= p["greedy_sr_of_the_beams"] and p["true_plan_nll"] > 0
    assert 0 <= p["ece_model"] <= 1 and 0 <= p["ece_calibrated"] <= 1 and 0 <= p["mode_precision"] <= 1
    assert 0 <= p["ece_platt"] <= 1 and len(p["platt"]) == 2 and "ECE %, Platt" in (workdir / "results.md").read_text()
    assert p["chosen"] == min(p["validation_ece"], key=p["validation_ece"].get)  # the lower held-out ECE
    assert sum(p["reliability_model"]["count"]) == sum(p["reliability_platt"]["count"]) == results["test_windows"]
    assert (workdir / "figures" / "reliability.png").read_bytes()[:4] == b"\x89PNG"
    assert {"PlaTe, beam 3, task-aware (top 1 task)", "PlaTe, beam 3, task-aware (top 3 tasks)"} <= set(rows)
    assert 0 <= results["task_classifier"]["test_accuracy"] <= 1
    assert "MLP read-out of (o_1, o_g) + prior, Viterbi" in rows and 0 <= results["viterbi"]["beam_3_agrees"] <= 1


def test_protocols_show_each_lineages_metrics_from_the_command_line(evaluated):
    _, workdir, _, _ = evaluated
    out = subprocess.run(
        [sys.executable, str(ROOT / "evaluate.py"), "--rescore", str(workdir), "--protocol", "p3iv_schema"],
        capture_output=True, text=True, check=True, cwd=ROOT,
    ).stdout  # fmt: skip
    assert "A generated world" in out and "mAcc % (P3IV: macro precision)" in out and "reproduced" in out
    random_row = next(line for line in out.splitlines() if line.startswith("| Random |"))
    saved = predictions.read(workdir / "predictions.npz")
    expected = metrics.legacy_bitwise_miou(saved.plans["Random"], saved.true_actions, batch_size=1)
    assert float(random_row.split("|")[-2]) == pytest.approx(100 * expected, abs=0.005) and expected > 0.1
    with pytest.raises(ValueError, match="--protocol must be one of"):
        evaluation.rescore(workdir, protocol="nope")


def test_seeds_trained_apart_evaluate_as_one_run_of_their_seeds(evaluated, tmp_path):
    config, workdir, _, results = evaluated
    other = tmp_path / "seed1"
    trained = training.train_and_evaluate(tiny_config(config.data.cache_dir, **EVAL, seed=1), other)
    merged = seed_ensemble.evaluate_seeds([workdir, other], tmp_path / "both")
    rows = {row["method"]: row for row in results["methods"]}
    for name, seed_1 in (("PlaTe, greedy", trained["test"]["sr"]), ("DDN, greedy", None)):
        seed_rows = merged["seeds"][name]["per_seed"]
        assert [s["seed"] for s in seed_rows] == [0, 1]
        assert seed_rows[0]["sr"] == pytest.approx(rows[name]["sr"])  # seed 0's own evaluation
        if seed_1 is not None:
            assert seed_rows[1]["sr"] == pytest.approx(seed_1)  # seed 1's own training run
        assert merged["seeds"][name]["sr"]["mean"] == pytest.approx(np.mean([s["sr"] for s in seed_rows]))
    assert {"PlaTe, ensemble of 2, greedy", "PlaTe, ensemble of 2, beam 3"} <= {m["method"] for m in merged["methods"]}
    assert merged["checkpoint"]["step"] == [results["checkpoint"]["step"], trained["best_step"]]
    assert json.loads((tmp_path / "both" / "results.json").read_text()) == json.loads(json.dumps(merged))
    with pytest.raises(ValueError, match=r"has config.seed 0; run 1 of the list must be seed 2"):
        seed_ensemble.evaluate_seeds([other, workdir], tmp_path / "swapped")
    recorded = json.loads((other / "config.json").read_text())
    recorded["loss"]["state_weight"] += 1.0
    (tmp_path / "other_loss").mkdir()
    (tmp_path / "other_loss" / "config.json").write_text(json.dumps(recorded))
    with pytest.raises(ValueError, match=r"trained with another config than .*config.loss.state_weight"):
        seed_ensemble.evaluate_seeds([workdir, tmp_path / "other_loss"], tmp_path / "mixed")
