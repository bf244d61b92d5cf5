"""The experiments' own computations: the UR5 state probe's open-loop passes and its linear probe, the recipe's
validation summary, its paired differences and its rows' configs, the UR5 runs' closed-loop pairing and their
means over seeds, the UR5 decoding-time levers' planners, and the parts of UR5's held-out appearances."""

import json
from pathlib import Path
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments import (
    parse_runs,
    recipe,
    ur5_across_seeds,
    ur5_closed_loop,
    ur5_lighting,
    ur5_states,
    ur5_test_time,
)
from plate_jax import metrics, steps
from plate_jax.config import synthetic_config, ur5_config
from plate_jax.envs import render
from plate_jax.models import EncoderConfig, PlanningTransformer
from plate_jax.models.plate import init_cache
from plate_jax.planning import plan
from plate_jax.workdir import record_config

MODEL = PlanningTransformer(num_actions=5, max_len=3, d_model=32, num_layers=2, num_heads=4, mlp_dim=64, dropout=0.0)


def test_open_loop_passes_equal_decoding_on_the_models_own_states():
    obs = jax.random.normal(jax.random.key(0), (4, 4, 10))
    actions = jnp.array([[1, 2, 3], [0, 0, 0], [4, 3, 2], [2, 2, 1]])
    variables = MODEL.init(jax.random.key(1), obs, actions)
    out = ur5_states.passes(MODEL, variables, obs, actions)
    _, observed_next, observed_logits = MODEL.apply(variables, obs, actions)
    np.testing.assert_allclose(out["observed_next"], observed_next, atol=1e-5)
    np.testing.assert_allclose(out["observed_logits"], observed_logits, atol=1e-5)
    # Planning's decoding, one cached token at a time, fed s_1 and then its own predicted states.
    prev = jnp.concatenate([jnp.full((4, 1), -1), actions[:, :-1]], 1)
    cache, state, nexts, logits = init_cache(MODEL, 4), out["states"][:, :1], [], []
    for t in range(3):
        hidden, logits_t, cache = MODEL.apply(
            variables, state, prev[:, t : t + 1], out["states"][:, -1], index=t, cache=cache, method=MODEL.step
        )
        state = MODEL.apply(variables, hidden, actions[:, t : t + 1], method=MODEL.next_state)
        nexts.append(state)
        logits.append(logits_t)
    np.testing.assert_allclose(out["open_loop_next"], jnp.concatenate(nexts, 1), atol=1e-5)
    np.testing.assert_allclose(out["open_loop_logits"], jnp.concatenate(logits, 1), atol=1e-5)
    assert not np.allclose(out["open_loop_next"][:, 1:], observed_next[:, 1:])  # position 1 alone sees no prediction
    np.testing.assert_allclose(out["open_loop_next"][:, 0], observed_next[:, 0], atol=1e-5)


def test_views_of_the_same_images_plan_as_the_model_and_goal_reranking_picks_by_the_distance_to_the_goal():
    model = PlanningTransformer(num_actions=7, max_len=3, encoder=EncoderConfig("conv"), d_model=16, num_layers=1,
                                num_heads=2, mlp_dim=16, dropout=0.0)  # fmt: skip
    images = jax.random.randint(jax.random.key(0), (5, 2, 32, 32, 3), 0, 256).astype(jnp.uint8)
    starts, goals = images[:, 0], images[:, 1]
    variables = model.init(jax.random.key(1), jnp.zeros((1, 4, 32, 32, 3), jnp.uint8), jnp.zeros((1, 3), jnp.int32))
    alone = plan(model, variables, starts, goals, horizon=3, beam_size=ur5_test_time.BEAM).beams
    same = plan(ur5_test_time.Views(model, 3, steps.Augmentation()), variables, starts, goals, horizon=3,
                beam_size=ur5_test_time.BEAM).beams  # fmt: skip
    np.testing.assert_array_equal(same.actions, alone.actions)  # three copies of the images average to one
    np.testing.assert_allclose(same.log_prob, alone.log_prob, rtol=1e-5)
    shifted = ur5_test_time.Views(model, 3, steps.Augmentation(shift=4, colour=True))
    views = plan(shifted, variables, starts, goals, horizon=3, beam_size=ur5_test_time.BEAM).beams
    assert not np.allclose(views.log_prob, alone.log_prob)  # views 1 and 2 are other images
    unweighted = ur5_test_time.GoalReranked(model, 0.0)(variables, starts, goals, 3)
    np.testing.assert_array_equal(unweighted, alone.actions[:, 0])  # weight 0: the beam search's best
    goal_states = plan(model, variables, goals, goals, horizon=3).states[:, 0]  # s_1 planning from o_g: f(o_g, o_g)
    distance = ((alone.states[:, :, -1] - goal_states[:, None]) ** 2).mean(-1)
    nearest = ur5_test_time.GoalReranked(model, None)(variables, starts, goals, 3)
    np.testing.assert_array_equal(nearest, alone.actions[np.arange(5), distance.argmin(1)])


def test_probe_reads_a_linear_offset_exactly_and_r2_of_the_mean_is_zero():
    rng = np.random.default_rng(0)
    states = rng.normal(size=(200, 8))
    offsets = states[:, :3] @ rng.normal(size=(3, 3)) + 0.5
    read = ur5_states.probe(states, offsets)
    assert ur5_states.r2(read(states), offsets) > 0.999
    assert abs(ur5_states.r2(np.broadcast_to(offsets.mean(0), offsets.shape), offsets)) < 1e-12


def test_validation_summary_is_each_variants_mean_and_worst_difference_from_its_pair_over_its_worlds():
    longer = "round 3 for 130 epochs"  # paired with round 3, not with round 2
    rows = [
        {"world": "a", "variant": "round 2", "val_sr": 0.50},
        {"world": "a", "variant": "x", "val_sr": 0.54},
        {"world": "b", "variant": "round 2", "val_sr": 0.30},
        {"world": "b", "variant": "x", "val_sr": 0.28},
        {"world": "b", "variant": "y", "val_sr": 0.31},
        {"world": "c", "variant": "y", "val_sr": 0.90},  # no round 2 row on c: not compared
        {"world": "c", "variant": recipe.ROUND_3_NAME, "val_sr": 0.40},
        {"world": "c", "variant": longer, "val_sr": 0.43},
        {"world": "a", "variant": longer, "val_sr": 0.99},  # no round 3 row on a: not compared
        {"world": "d", "variant": recipe.ROUND_3_NAME, "val_sr": 0.60},  # its first run; another was paired:
        {"world": "d", "variant": longer, "val_sr": 0.70, "val_paired_sr": 0.75},  # the pairing's own SR counts
    ]
    x, y, longer_row = recipe.validation_summary(rows)  # round 3 has no round 2 row on c: not compared
    assert (x["variant"], x["worlds"], y["variant"], y["worlds"]) == ("x", ["a", "b"], "y", ["b"])
    np.testing.assert_allclose([x["mean"], x["worst"], y["mean"], y["worst"]], [0.01, -0.02, 0.01, 0.01])
    assert (longer_row["variant"], longer_row["worlds"]) == (longer, ["c", "d"])
    assert longer_row["paired_with"] == recipe.ROUND_3_NAME
    np.testing.assert_allclose([longer_row["mean"], longer_row["worst"]], [-0.01, -0.05])


def test_paired_differences_are_each_splits_sr_minus_the_baselines_on_its_own_windows():
    """Validation and test have their own windows: the baseline right on every validation window and on none of the
    test windows, the variant right on half of each."""
    split = lambda n: SimpleNamespace(actions=np.zeros((n, 3), np.int32), video=np.arange(n))  # noqa: E731
    data = SimpleNamespace(val=split(8), test=split(6))
    right, wrong = np.zeros((1, 3), np.int32), np.ones((1, 3), np.int32)
    runs = {
        "round 2": {"plans": {"val": np.repeat(right, 8, 0), "test": np.repeat(wrong, 6, 0)}, "data": data, "seed": 0},
        "x": {"plans": {"val": np.concatenate([np.repeat(right, 4, 0), np.repeat(wrong, 4, 0)]),
                        "test": np.concatenate([np.repeat(right, 3, 0), np.repeat(wrong, 3, 0)])}},
    }  # fmt: skip
    rows = {"round 2": {"val_sr": 1.0, "test_sr": 0.0}, "x": {"val_sr": 0.5, "test_sr": 0.5}}
    recipe.paired_differences(rows, runs)
    assert rows["round 2"] == {"val_sr": 1.0, "test_sr": 0.0}
    np.testing.assert_allclose([rows["x"]["val_sr_minus_baseline"], rows["x"]["test_sr_minus_baseline"]], [-0.5, 0.5])
    assert (rows["x"]["val_paired_sr"], rows["x"]["test_paired_sr"]) == (1.0, 0.0)  # the pair's, in this pairing
    (val_low, val_high), (test_low, test_high) = (
        rows["x"]["val_sr_minus_baseline_interval"],
        rows["x"]["test_sr_minus_baseline_interval"],
    )
    assert val_low < -0.5 < val_high < 0 < test_low < 0.5 < test_high


def test_a_change_to_round_3_is_paired_with_round_3_and_a_pair_not_run_is_not_computed():
    split = lambda n: SimpleNamespace(actions=np.zeros((n, 3), np.int32), video=np.arange(n))  # noqa: E731
    data = SimpleNamespace(val=split(4), test=split(4))
    right, wrong = np.zeros((2, 3), np.int32), np.ones((2, 3), np.int32)
    longer, round_3 = "round 3 for 130 epochs", recipe.ROUND_3_NAME
    runs = {
        round_3: {"plans": {"val": np.concatenate([right, right]), "test": np.concatenate([wrong, wrong])},
                  "data": data, "seed": 0},
        longer: {"plans": {"val": np.concatenate([right, wrong]), "test": np.concatenate([right, wrong])}},
    }  # fmt: skip
    rows = {round_3: {"val_sr": 1.0, "test_sr": 0.0}, longer: {}}  # round 3's pair (round 2) did not run
    recipe.paired_differences(rows, runs)
    assert rows[round_3] == {"val_sr": 1.0, "test_sr": 0.0}
    np.testing.assert_allclose(
        [rows[longer]["val_sr_minus_baseline"], rows[longer]["test_sr_minus_baseline"]], [-0.5, 0.5]
    )


def test_a_row_run_again_only_as_a_pair_keeps_its_first_record():
    earlier, again = {"val_sr": 0.6, "val_sr_minus_baseline": 0.02}, {"val_sr": 0.62}
    assert recipe.recorded(earlier, again, pair_ran=False) is earlier  # ran as another row's pair
    assert recipe.recorded(earlier, again, pair_ran=True) is again  # paired again itself
    assert recipe.recorded(None, again, pair_ran=False) is again


def test_every_recipe_row_config_builds_with_its_overrides_or_is_refused_by_name():
    for world in recipe.WORLDS:
        for variant, (config_variant, overrides) in recipe.VARIANTS.items():
            if world.startswith("ur5") and config_variant:
                with pytest.raises(ValueError, match=f"configs/{world}.py:{config_variant}"):
                    recipe.row_config(world, variant, root="")
                continue
            flat = recipe.row_config(world, variant, root="DATA").to_dict()
            for key, value in {**recipe.WORLDS[world][1], **overrides}.items():
                node = flat
                for part in key.split("."):
                    node = node[part]
                assert node == value, (world, variant, key)
    row = lambda variant: recipe.row_config("synthetic_t3", variant, root="").to_dict()  # noqa: E731
    round_2, round_3, default = row(recipe.BASELINE), row(recipe.ROUND_3_NAME), row(recipe.RECIPE)
    assert default == synthetic_config(3).to_dict()  # the configs' default, as it is
    assert round_3["model"]["plate"].pop("goal_input") is False and default["model"]["plate"].pop("goal_input")
    assert round_3 == default  # round 3 is the recipe without the goal state in every token, and nothing else
    assert round_2["model"]["plate"].pop("goal_input") is False
    assert round_2["train"].pop("action_dropout") == 0.0 and round_3["train"].pop("action_dropout") == 0.25
    assert round_2 == round_3  # round 2 is round 3 without action dropout
    ur5_round_2, ur5_goal = (
        recipe.row_config("ur5_t3", variant, root="").to_dict()
        for variant in (recipe.BASELINE, "round 2 with the goal state in every token")
    )
    assert ur5_round_2 == ur5_config(3).to_dict()  # on UR5, round 2 is ur5_config as it is
    ur5_t4_round_2 = recipe.row_config("ur5_t4", recipe.BASELINE, root="").to_dict()
    assert ur5_t4_round_2 == ur5_config(4).to_dict()
    configured_t4 = recipe.config_module("ur5_t4").get_config().to_dict()
    assert configured_t4["train"].pop("select_on") == "open_loop_success"  # since stop 45
    plate_fields = configured_t4["model"]["plate"], ur5_t4_round_2["model"]["plate"]
    assert [fields.pop("state_sees_action") for fields in plate_fields] == [True, False]  # since stop 60
    assert configured_t4["train"].pop("num_epochs") == 80 and ur5_t4_round_2["train"].pop("num_epochs") == 40  # stop 46
    assert ur5_t4_round_2["train"].pop("select_on") == "sr" and ur5_t4_round_2 == configured_t4
    configured = recipe.config_module("ur5_t3").get_config().to_dict()
    assert configured["train"].pop("select_on") == "open_loop_success"  # since stop 44 (README, Table II)
    shifts_of_12 = recipe.row_config("ur5_t3", "round 2 with shifts of up to 12 pixels", root="").to_dict()
    assert configured["train"].pop("num_epochs") == 80 and shifts_of_12["train"].pop("num_epochs") == 40  # stop 52
    assert configured["train"].pop("ema_decay") == 0.999 and shifts_of_12["train"].pop("ema_decay") == 0  # stop 62
    assert shifts_of_12["train"].pop("select_on") == "sr" and shifts_of_12 == configured
    assert ur5_goal["model"]["plate"].pop("goal_input") and not ur5_round_2["model"]["plate"].pop("goal_input")
    assert ur5_goal == ur5_round_2  # round 4's lever, and nothing else
    ur5 = recipe.row_config("ur5_t3", "with the recipe's optimiser", root="")
    assert (ur5.train.optimizer, ur5.train.schedule, ur5.model.encoder.kind) == ("adamw", "cosine", "conv")


def test_ur5_closed_loop_pairs_each_plate_row_with_the_first_runs_on_the_same_episodes(tmp_path):
    def table_ii(greedy, beam, seed=0):
        def row(method, success):
            cells = {}
            for a in ur5_closed_loop.APPEARANCES:
                cells.update({a: float(np.mean(success)), f"{a}_interval": (0.0, 1.0), f"{a}_episodes": success})
            return {"method": method, **cells}

        methods = [row("PlaTe, greedy", greedy), row("PlaTe, beam 2", beam), row("Random", [0.0] * 4)]
        return {"horizon": 3, "episodes": 4, "seed": seed, "num_resamples": 1000, "level": 0.95, "methods": methods}

    first, second = table_ii([1, 0, 0, 0], [1, 1, 0, 0]), table_ii([1, 1, 1, 0], [1, 1, 0, 0])
    rows = ur5_closed_loop.compare({"a": first, "b": second})
    assert [(r["run"], r["method"]) for r in rows] == [
        ("a", "PlaTe, greedy"), ("a", "PlaTe, beam 2"), ("b", "PlaTe, greedy"), ("b", "PlaTe, beam 2")
    ]  # fmt: skip
    assert "training_minus_first" not in rows[0] and rows[2]["training"] == 0.75
    low, high = rows[2]["held_out_minus_first_interval"]
    assert rows[2]["held_out_minus_first"] == 0.5 and 0.0 <= low <= 0.5 <= high <= 1.0  # episodes 2 and 3 turn right
    assert rows[3]["training_minus_first"] == 0.0 and rows[3]["training_minus_first_interval"] == (0.0, 0.0)
    with pytest.raises(ValueError, match="does not share 'a'"):
        ur5_closed_loop.compare({"a": table_ii([1] * 4, [1] * 4), "c": table_ii([1] * 4, [1] * 4, seed=1)})
    (tmp_path / "results.json").write_text(json.dumps({"methods": [{"method": "PlaTe, greedy", "training": 0.5}]}))
    with pytest.raises(ValueError, match=f"{tmp_path / 'results.json'}: not a Table II with per-episode"):
        ur5_closed_loop.load(tmp_path)
    (tmp_path / "results_latest.json").write_text(json.dumps(first))  # another checkpoint's Table II, named
    record_config(ur5_config(horizon=3), tmp_path)
    latest = ur5_closed_loop.load(tmp_path / "results_latest.json")  # its config is the workdir's
    assert latest["methods"] == json.loads(json.dumps(first["methods"])) and latest["seed"] == ur5_config(3).seed


def test_ur5_closed_loop_keeps_earlier_runs_paired_with_the_same_first_run():
    row = lambda run, method="PlaTe, greedy": {"run": run, "method": method}  # noqa: E731
    earlier = [row("a"), row("old"), row("b")]
    rows = [row("a"), row("a", "PlaTe, beam 2"), row("b", "PlaTe, beam 2")]
    assert ur5_closed_loop.merged(earlier, rows) == [row("a"), row("a", "PlaTe, beam 2"), row("old"),
                                                     row("b", "PlaTe, beam 2")]  # fmt: skip
    assert ur5_closed_loop.merged([row("c"), row("old")], rows) == rows  # paired with another first run: dropped


def test_ur5_lighting_changes_the_light_and_the_hues_each_alone_and_refuses_twins_that_differ_elsewhere():
    training = render.sample_appearance(jax.random.key(0))
    held_out = render.sample_appearance(jax.random.key(0), held_out=True)
    parts = ur5_lighting.appearances(training, held_out)
    assert list(parts) == ["training", "held-out light", "held-out hues", "held-out"]
    for name, appearance in parts.items():
        for field in training._fields:
            from_held_out = (field == "light" and "hues" not in name) or (field != "light" and "light" not in name)
            source = held_out if name != "training" and from_held_out else training
            actual, expected = getattr(appearance, field), getattr(source, field)
            np.testing.assert_array_equal(actual, expected, err_msg=f"{name}: {field}")
    assert not np.allclose(parts["held-out light"].light, training.light)
    assert not np.allclose(parts["held-out hues"].block, training.block)
    with pytest.raises(ValueError, match=r"differ from their training twins in \['eye'"):
        ur5_lighting.appearances(training, held_out._replace(eye=held_out.eye + 1))


def test_ur5_lighting_pairs_each_appearance_with_training_and_each_run_with_its_seeds_first():
    def run(training, held_out, seed=0):
        return {"step": 1, "horizon": 3, "seed": seed, "setup": {"num_val_episodes": 4},
                "success": {"greedy, training": training, "greedy, held-out": held_out}}  # fmt: skip

    rows = {"a": run([1, 1, 1, 0], [1, 0, 0, 0]), "b": run([1, 1, 1, 1], [1, 1, 0, 0]),
            "c": run([1, 1, 0, 0], [1, 1, 0, 0], seed=1)}  # fmt: skip
    lines = {line.split(" | ")[0]: line for line in ur5_lighting.markdown(rows).splitlines() if line.startswith("| ")}
    assert lines["| a"].startswith("| a | 1 | 75 | 25 (-50 [") and lines["| b"].startswith("| b | 1 | 100 | 50 (-50 [")
    assert lines["| c"] == "| c | 1 | 50 | 50 (+0 [+0, +0]) |"
    assert lines["| b minus a"] == "| b minus a |  | +25 [+0, +75] | +25 [+0, +75] |"  # one episode of four turns right
    mean = lines["| the mean of 2 seeds' first runs"]  # a and c, not b: b is a's seed again
    low, high = metrics.seed_interval([-0.5, 0.0])
    assert mean == f"| the mean of 2 seeds' first runs |  | 62.5 | 37.5 (-25.0 [{100 * low:+.1f}, {100 * high:+.1f}]) |"
    assert not any(key.startswith("| c minus") for key in lines)


def test_ur5_lighting_averages_a_levers_paired_differences_over_its_seeds_with_a_student_t_interval():
    def run(training, seed):
        return {"step": 1, "horizon": 3, "seed": seed, "setup": {"num_val_episodes": 4},
                "success": {"greedy, training": training}}  # fmt: skip

    rows = {"base, seed 0": run([1, 1, 0, 0], 0), "base, seed 1": run([1, 0, 0, 0], 1),
            "cosine, seed 0": run([1, 1, 1, 0], 0), "cosine, seed 1": run([1, 1, 1, 1], 1),
            "tone, seed 0": run([0, 0, 0, 0], 0)}  # fmt: skip
    lines = {line.split(" | ")[0]: line for line in ur5_lighting.markdown(rows).splitlines() if line.startswith("| ")}
    assert lines["| cosine, seed 1 minus base, seed 1"].startswith("| cosine, seed 1 minus base, seed 1 |  | +75 [")
    low, high = metrics.seed_interval([0.25, 0.75])  # seed 0: 75 - 50; seed 1: 100 - 25
    mean = lines["| cosine minus base, the mean of 2 seeds"]
    assert mean == f"| cosine minus base, the mean of 2 seeds |  | +50.0 [{100 * low:+.1f}, {100 * high:+.1f}] |"
    assert "| tone minus base, the mean of 1 seeds" not in lines  # one seed: its own paired row only


def test_ur5_across_seeds_is_each_rows_mean_over_runs_with_a_student_t_interval_and_skips_a_row_one_run_lacks():
    def table_ii(seed, plate, ddn, methods=("PlaTe, beam 2", "DDN, beam 2")):
        cell = lambda value: {"training": value, "training_interval": (0.0, 1.0), "held_out": value / 2,  # noqa: E731
                              "held_out_interval": (0.0, 0.5)}  # fmt: skip
        rows = [{"method": m, **cell(v)} for m, v in zip(methods, (plate, ddn), strict=True)]
        comparisons = [{"method": methods[0], "baseline": methods[1], **cell(plate - ddn)}]
        return {"horizon": 4, "episodes": 50, "level": 0.95, "seed": seed, "methods": rows, "comparisons": comparisons}

    runs = {"s0": table_ii(0, 0.5, 0.6), "s1": table_ii(1, 0.6, 0.5), "s2": table_ii(2, 0.7, 0.4)}
    summary = ur5_across_seeds.summarise(runs)
    assert [r["method"] for r in summary["methods"]] == ["PlaTe, beam 2", "DDN, beam 2"]
    assert summary["seeds"] == [0, 1, 2]
    (difference,) = summary["comparisons"]
    assert difference["baseline"] == "DDN, beam 2" and difference["training"] == pytest.approx(0.1)
    low, high = difference["training_interval"]  # differences -0.1, 0.1, 0.3: sd 0.2, t(0.975, 2) = 4.303
    assert (low + high) / 2 == pytest.approx(0.1) and high - low == pytest.approx(2 * 4.303 * 0.2 / np.sqrt(3), 1e-3)
    assert difference["held_out"] == pytest.approx(0.05)
    assert difference["training_runs"][2]["training"] == pytest.approx(0.3)  # each run's own cell, kept
    runs["s3"] = table_ii(3, 0.5, 0.5, methods=("PlaTe, beam 2", "Random"))  # no DDN row, no DDN pair
    summary = ur5_across_seeds.summarise(runs)
    assert [r["method"] for r in summary["methods"]] == ["PlaTe, beam 2"] and summary["comparisons"] == []
    assert "| PlaTe, beam 2 | held-out | 25.00 [0.00, 50.00] |" in ur5_across_seeds.markdown(summary)
    with pytest.raises(ValueError, match="distinct seeds, got seeds \\[0, 0\\]"):
        ur5_across_seeds.summarise({"a": table_ii(0, 0.5, 0.5), "b": table_ii(0, 0.5, 0.5)})
    with pytest.raises(ValueError, match="run 'b' does not share 'a'"):
        ur5_across_seeds.summarise({"a": table_ii(0, 0.5, 0.5), "b": {**table_ii(1, 0.5, 0.5), "horizon": 3}})


def test_runs_on_the_command_line_keep_their_order_and_a_name_may_hold_an_equals_sign(tmp_path, capsys):
    runs, out = parse_runs("doc", ["--runs", "b=w/b", "weight=1, 15 epochs=w/x", "--out", str(tmp_path / "results")])
    assert list(runs.items()) == [("b", Path("w/b")), ("weight=1, 15 epochs", Path("w/x"))] and out.is_dir()
    with pytest.raises(SystemExit):
        parse_runs("doc", ["--runs", "workdirs/run"])
    assert "--runs takes NAME=WORKDIR, got 'workdirs/run'" in capsys.readouterr().err
