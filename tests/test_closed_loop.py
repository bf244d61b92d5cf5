"""UR5 data as PlanningSets, and closed-loop evaluation: sanity baselines, and planning inside the jitted loop."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from tiny import assert_matches_golden, tiny_config

from plate_jax import evaluation, planner, training
from plate_jax.config import base_config
from plate_jax.data import load_datasets, ur5
from plate_jax.envs import closed_loop, reacher
from plate_jax.models import EncoderConfig, PlanningTransformer
from plate_jax.planning import plan

SETUP = ur5.UR5Config(
    num_demos=3, num_val_demos=1, num_val_episodes=4, num_test_episodes=6, image_size=32, num_distractors=1
)
ENV = reacher.ReacherConfig()
KEY = jax.random.key(0)


def data_config():
    config = base_config()
    config.data.source, config.data.horizon = "ur5", 3
    config.data.ur5 = dataclasses.asdict(SETUP)
    return config.data


@pytest.fixture(scope="module")
def data():
    return load_datasets(data_config())


def test_validation_episodes_are_their_own_draw_apart_from_the_test_episodes():
    val, val_appearances = ur5.evaluation_setup(SETUP, ENV, 3, split="val")
    test, _ = ur5.evaluation_setup(SETUP, ENV, 3)
    assert val.start.shape == (SETUP.num_val_episodes, 3) and len(val_appearances.eye) == SETUP.num_val_episodes
    assert not np.isclose(np.asarray(val.start)[:, None], np.asarray(test.start)[None]).all(-1).any()
    with pytest.raises(ValueError, match="split must be 'val' or 'test', got 'train'"):
        ur5.evaluation_setup(SETUP, ENV, 3, split="train")


def test_demonstration_windows_follow_the_expert(data):
    demo_key = jax.random.split(jax.random.fold_in(KEY, 0), 3)[0]  # as ur5.demonstration_windows derives it
    demos = jax.vmap(lambda k: reacher.demonstration(ENV, k))(jax.random.split(demo_key, 3))
    assert len(data.train) == int((demos.length - 3 + 1).sum())
    first_three = np.asarray(demos.actions[0, :5])[np.arange(3)[:, None] + np.arange(3)]  # windows at t = 0, 1, 2
    np.testing.assert_array_equal(data.train.actions[:3], first_three)
    assert data.train.obs.shape[1:] == (4, 32, 32, 3) and data.train.obs.dtype == np.uint8
    assert (data.train.obs[:, 0] != data.train.obs[:, 1]).any(axis=(1, 2, 3)).all()  # every move shows
    episodes, _ = ur5.evaluation_setup(SETUP, ENV, 3)
    np.testing.assert_array_equal(data.test.actions, episodes.moves)
    assert "3 demonstrations" in str(data.report)


def test_window_positions_are_the_scenes_of_the_windows(data):
    tips, blocks = ur5.window_positions(data_config(), "train")
    assert tips.shape == (len(data.train), 4, 3) and blocks.shape == (len(data.train), 3)
    expert = jax.vmap(jax.vmap(reacher.expert_action, (None, 0, None)), (None, 0, 0))
    np.testing.assert_array_equal(expert(ENV, tips[:, :3], blocks), data.train.actions)  # the expert's own moves
    tips, blocks = ur5.window_positions(data_config(), "test")
    moves = np.asarray(reacher.DIRECTIONS_7x3)[data.test.actions] * ENV.step_size
    np.testing.assert_allclose(tips[:, 1:] - tips[:, :-1], moves, atol=1e-6)  # noise-free moves from the start
    np.testing.assert_allclose(tips[:, -1], blocks, atol=1e-6)  # the goal image shows the fingertip at the block
    with pytest.raises(ValueError, match="split must be"):
        ur5.window_positions(data_config(), "validation")


def test_sanity_baselines_in_closed_loop():
    episodes, appearances = ur5.evaluation_setup(SETUP, ENV, 3)
    _, positions, success = closed_loop.expert(ENV, episodes, KEY, horizon=3)
    assert bool(success.all()) and positions.shape == (6, 4, 3)
    _, positions, success = closed_loop.run(ENV, closed_loop.NonePlanner(), None, episodes, appearances, KEY,
                                            horizon=3, size=32)  # fmt: skip
    assert not bool(success.any())
    np.testing.assert_array_equal(positions[:, -1], episodes.start)


def test_random_success_counts_the_plans_that_reach_the_block():
    # block 3 moves Right of the middle of the box; with a 6 cm radius (2.4 moves) the endpoints that succeed are
    # (3,0,0): RRR, 1 plan; (2,0,0): RR + None, 3; (2,+-1,0), (2,0,+-1): RR + a side move, 4 x 3; (1,0,0): R + 2 None,
    # RRL, or R + two opposite side moves, 3 + 3 + 12; (1,+-1,0), (1,0,+-1): R + a side move + None, 4 x 6.
    start = jnp.array([0.0, 0.05, 0.75])
    episodes = reacher.Episode(start[None], (start + jnp.array([0.075, 0, 0]))[None], jnp.array([[4, 4, 4]]))
    env = dataclasses.replace(ENV, success_radius=0.06)
    expected = (1 + 3 + 12 + 18 + 24) / 7**3
    np.testing.assert_allclose(closed_loop.random_success(env, episodes, horizon=3), [expected], rtol=1e-6)


def test_the_jitted_loop_plans_what_plan_returns_and_replanning_starts_alike():
    episodes, appearances = ur5.evaluation_setup(SETUP, ENV, 3)
    model = PlanningTransformer(num_actions=7, max_len=3, encoder=EncoderConfig("conv"), d_model=16, num_layers=1,
                                num_heads=2, mlp_dim=16)  # fmt: skip
    params = model.init(KEY, jnp.zeros((1, 4, 32, 32, 3), jnp.uint8), jnp.zeros((1, 3), jnp.int32))
    planner = closed_loop.BeamPlanner(model, 2)
    actions, positions, _ = closed_loop.run(ENV, planner, params, episodes, appearances, KEY, horizon=3, size=32)
    image_key = jax.random.split(KEY, 3)[0]  # run renders its images from the first part of its key
    starts, goals = closed_loop.episode_images(episodes, appearances, image_key, 32)
    np.testing.assert_array_equal(actions, plan(model, params, starts, goals, horizon=3, beam_size=2).actions)
    replanned, _, _ = closed_loop.run(ENV, planner, params, episodes, appearances, KEY, horizon=3, size=32, replan=True)
    np.testing.assert_array_equal(replanned[:, 0], actions[:, 0])
    again, _, _ = closed_loop.run(ENV, planner, params, episodes, appearances, KEY, horizon=3, size=32)
    np.testing.assert_array_equal(again, actions)  # a pure function of the key
    moved = np.linalg.norm(np.diff(np.asarray(positions), axis=1), axis=-1)
    np.testing.assert_allclose(moved[np.asarray(actions) > 0], 0.025, atol=0.012)  # one noisy step per move


def test_evaluate_writes_table_ii_for_a_tiny_trained_run(tmp_path):
    overrides = {
        "data.source": "ur5", "data.ur5": dataclasses.asdict(SETUP), "model.encoder.kind": "conv",
        "train.num_epochs": 2, "train.eval_every": 1, "eval.beam_sizes": (1, 2), "eval.num_resamples": 100,
        "eval.num_examples": 2,
    }  # fmt: skip
    config = tiny_config(tmp_path / "cache", **overrides)
    training.train_and_evaluate(config, tmp_path / "run")
    results = evaluation.evaluate(config, tmp_path / "run")
    rows = {row["method"]: row for row in results["methods"]}
    assert rows["Expert (true state)"]["training"] == 1.0 and rows["All None"]["held_out"] == 0.0
    assert {"PlaTe, beam 2, replanning after each step", "DDN, beam 2", "Retrieval (RB)", "Random"} <= set(rows)
    assert 0.04 < rows["Random, expected over all 7^T plans (no execution noise)"]["training"] < 0.35
    for row in rows.values():
        for key in ("training", "held_out"):
            low, high = row[f"{key}_interval"]
            assert low <= row[key] <= high and len(row[f"{key}_episodes"]) == SETUP.num_test_episodes
            assert np.mean(row[f"{key}_episodes"]) == pytest.approx(row[key])  # the episodes' outcomes, kept
    assert "| Expert (true state) | 3 | 100.00 [100.00, 100.00] |" in (tmp_path / "run" / "results.md").read_text()
    compared = {(c["method"], c["baseline"]): c for c in results["comparisons"]}
    assert ("PlaTe, beam 2", "DDN, beam 2") in compared and ("PlaTe, beam 2", "PlaTe, greedy") in compared
    for (method, baseline), c in compared.items():
        for key in ("training", "held_out"):  # paired on the same episodes: the difference of the two rows
            assert c[key] == pytest.approx(rows[method][key] - rows[baseline][key])
    assert "| PlaTe, beam 2 | DDN, beam 2 | " in (tmp_path / "run" / "results.md").read_text()
    assert (tmp_path / "run" / "figures" / "episodes.png").exists()
    assert_matches_golden(results, "tiny_table_ii")  # every row and interval, as recorded (tests/golden)


def test_several_seeds_report_each_seeds_closed_loop_success_their_mean_and_the_ensemble(tmp_path):
    overrides = {
        "data.source": "ur5", "data.ur5": dataclasses.asdict(SETUP), "model.encoder.kind": "conv",
        "train.num_epochs": 1, "train.num_seeds": 2, "train.seed_chunk": 1, "eval.beam_sizes": (1, 2),
        "eval.num_resamples": 100, "eval.num_examples": 1, "eval.readouts": False,
    }  # fmt: skip
    config = tiny_config(tmp_path / "cache", **overrides)
    training.train_and_evaluate(config, tmp_path / "run")
    results = evaluation.evaluate(config, tmp_path / "run")
    rows, seeds = {row["method"]: row for row in results["methods"]}, results["seeds"]
    assert set(seeds) == {"PlaTe, greedy", "PlaTe, beam 2", "PlaTe, beam 2, replanning after each step",
                          "DDN, beam 2", "DDN, beam 2, replanning after each step"}  # fmt: skip
    # each seed's success is that seed's greedy plans run alone, on the same images and noise
    episodes, appearances = ur5.evaluation_setup(SETUP, ENV, 3)
    run_key = jax.random.fold_in(jax.random.key(config.seed), 7)
    for s, entry in enumerate(seeds["PlaTe, greedy"]["per_seed"]):
        one = planner.load_planner(tmp_path / "run", seed=s)
        _, _, reached = closed_loop.run(
            ENV, closed_loop.BeamPlanner(one.model), one.variables, episodes, appearances, run_key, horizon=3, size=32
        )
        assert entry["seed"] == s and entry["training"] == pytest.approx(float(np.mean(reached)))
    for name, entry in seeds.items():
        for key in ("training", "held_out"):
            mean = np.mean([s[key] for s in entry["per_seed"]])
            low, high = entry[key]["interval"]
            assert entry[key]["mean"] == pytest.approx(mean) == pytest.approx(rows[name][key]) and low <= mean <= high
    ensemble = planner.load_planner(tmp_path / "run")  # the seeds as one planner
    _, _, reached = closed_loop.run(
        ENV,
        closed_loop.BeamPlanner(ensemble.model),
        ensemble.variables,
        episodes,
        appearances,
        run_key,
        horizon=3,
        size=32,
    )
    assert rows["PlaTe, ensemble of 2, greedy"]["training_episodes"] == np.asarray(reached, np.float64).tolist()
    compared = {(c["method"], c["baseline"]): c for c in results["comparisons"]}
    c = compared["PlaTe, ensemble of 2, greedy", "PlaTe, greedy"]
    assert c["held_out"] == pytest.approx(
        rows["PlaTe, ensemble of 2, greedy"]["held_out"] - rows["PlaTe, greedy"]["held_out"]
    )
    assert ("PlaTe, ensemble of 2, beam 2", "PlaTe, ensemble of 2, greedy") in compared
    ddn = planner.load_planner(tmp_path / "run" / "ddn")  # DDN trained with the same two seeds, planned as one
    _, _, reached = closed_loop.run(
        ENV, closed_loop.BeamPlanner(ddn.model, 2), ddn.variables, episodes, appearances, run_key, horizon=3, size=32
    )
    assert rows["DDN, ensemble of 2, beam 2"]["training_episodes"] == np.asarray(reached, np.float64).tolist()
    for method in ("PlaTe, ensemble of 2, beam 2", "PlaTe, ensemble of 2, beam 2, replanning after each step"):
        c = compared[method, method.replace("PlaTe", "DDN")]
        assert c["training"] == pytest.approx(rows[method]["training"] - rows[c["baseline"]]["training"])
    table = (tmp_path / "run" / "results.md").read_text().split("Each seed's success %")[1]
    assert "| PlaTe, beam 2 | held-out | " in table


def test_selecting_on_open_loop_success_keeps_the_checkpoint_whose_greedy_plans_reach_the_most_episodes(data, tmp_path):
    overrides = {
        "data.source": "ur5", "data.ur5": dataclasses.asdict(SETUP), "model.encoder.kind": "conv",
        "train.num_epochs": 3, "train.eval_every": 1, "train.select_on": "open_loop_success",
    }  # fmt: skip
    config = tiny_config(tmp_path / "cache", **overrides)
    results = training.train_and_evaluate(config, tmp_path / "run", data)
    lines = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    success = {line["step"]: line["open_loop_success"] for line in lines if line["split"] == "val"}
    assert len(success) == 3 and success[results["best_step"]] == max(success.values())
    assert results["selected_on"] == "open_loop_success"
    # The same number from the public pieces: the best checkpoint's greedy plans, executed on the validation episodes.
    best = planner.load_planner(tmp_path / "run")
    assert best.step == results["best_step"]
    episodes, appearances = data.val_episodes
    key = jax.random.fold_in(jax.random.key(config.seed), 8)
    _, _, reached = closed_loop.run(
        ENV, closed_loop.BeamPlanner(best.model), best.variables, episodes, appearances, key, horizon=3, size=32
    )
    assert results["val"]["open_loop_success"] == pytest.approx(float(np.mean(reached)))


def test_without_validation_episodes_selecting_on_open_loop_success_is_refused_by_name(tmp_path):
    overrides = {
        "data.source": "ur5", "data.ur5": dataclasses.asdict(dataclasses.replace(SETUP, num_val_episodes=0)),
        "model.encoder.kind": "conv", "train.select_on": "open_loop_success",
    }  # fmt: skip
    config = tiny_config(tmp_path / "cache", **overrides)
    assert load_datasets(config.data).val_episodes is None  # nothing to judge plans on; SR selection still runs
    with pytest.raises(ValueError, match=r"needs closed-loop validation episodes: .*num_val_episodes >= 1"):
        training.train_and_evaluate(config, tmp_path / "run")
    assert not (tmp_path / "run" / "checkpoints").exists()
