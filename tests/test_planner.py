"""load_planner: a trained run plans with no dataset, as evaluation plans it, inside the user's jit; the README's
example in a new process; invalid observations marked; out-of-range search options refused."""

import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from tiny import tiny_config

import plate_jax
from plate_jax import evaluation, planner, planning, readouts
from plate_jax.checkpointing import Checkpoints
from plate_jax.data import Datasets, load_datasets
from plate_jax.data.pipeline import LoadReport, PlanningSet
from plate_jax.models import DDN, Ensemble, PlanningTransformer, make_model
from plate_jax.planning import beam_search, plan
from plate_jax.steps import create_train_states, seed_slice

ROOT = Path(__file__).resolve().parents[1]
MODEL = PlanningTransformer(num_actions=3, max_len=4, d_model=16, num_layers=2, num_heads=2, mlp_dim=32, dropout=0.0)
OBS = jax.random.normal(jax.random.key(0), (5, 4, 8))


def init(model, horizon=3):
    return model.init(jax.random.key(1), jnp.zeros((1, horizon + 1, 8)), jnp.zeros((1, horizon), jnp.int32))


@pytest.fixture(scope="module")
def run(tiny_run, cache_dir):
    """The tiny run's workdir, its config and datasets, and the planner loaded from it."""
    workdir, results = tiny_run
    config = tiny_config(cache_dir)
    return workdir, results, config, load_datasets(config.data), plate_jax.load_planner(workdir)


def evaluation_variables(config, data, workdir, checkpoint="best"):
    """The model and variables evaluation.evaluate plans with (restored with the dataset, as it does)."""
    model = make_model(config, data.train.num_actions)
    trained = evaluation.trained(model, evaluation.restore(config, model, data, workdir, checkpoint))
    return model, trained.seeds[0], trained.step


def test_training_records_what_planning_needs(run):
    workdir, results, config, data, loaded = run
    spec = json.loads((workdir / "planner.json").read_text())
    assert spec["model"] == json.loads(config.model.to_json())
    assert (spec["horizon"], spec["num_actions"], spec["obs_shape"], spec["obs_dtype"]) == (3, 10, [16], "float32")
    assert loaded.action_names == data.train.action_names and loaded.num_actions == 10
    assert (loaded.horizon, loaded.obs_shape, loaded.step) == (3, (16,), results["best_step"])
    prior = planning.transition_log_prior(data.train.actions, data.train.num_actions)  # evaluation's prior
    np.testing.assert_array_equal(loaded.log_prior, prior)
    assert loaded.options == planner.SearchOptions(beam_size=1, max_discrepancy=None, prior_weight=0.0)  # no results
    assert not list(workdir.glob("*.pkl")) and not list(workdir.glob("*.pickle"))


@pytest.mark.parametrize("checkpoint", ["best", "latest"])
def test_loaded_planner_plans_as_evaluation_does(run, checkpoint):
    """Actions equal evaluation's plan_set on the restored checkpoint over the test windows; scores equal plan's."""
    workdir, _, config, data, _ = run
    loaded = plate_jax.load_planner(workdir, checkpoint)
    model, variables, step = evaluation_variables(config, data, workdir, checkpoint)
    assert loaded.step == step
    test, prior = data.test, jnp.asarray(loaded.log_prior)
    for options in ({"beam_size": 1}, {"beam_size": 3}, {"beam_size": 3, "max_discrepancy": 1.0},
                    {"beam_size": 3, "log_prior": prior, "prior_weight": 0.5}):  # fmt: skip
        reference = planning.plan_set(model, variables, test, batch_size=32, **options)
        call = {k: v for k, v in options.items() if k != "log_prior"}
        result = loaded(test.obs[:, 0], test.obs[:, -1], **call)
        np.testing.assert_array_equal(result.actions, reference)
        direct = plan(model, variables, test.obs[:, 0], test.obs[:, -1], horizon=3, **options)
        np.testing.assert_array_equal(result.beams.actions, direct.beams.actions)
        np.testing.assert_array_equal(result.score, direct.score)
        assert bool(result.valid.all())
    assert len({tuple(a) for a in reference.tolist()}) > 1  # not a constant plan


def test_task_aware_planning_uses_the_classifier_evaluation_fits(run):
    """task_top_k plans as plan does with evaluation's task classifier (fit on the same train and validation
    windows) and the training plans' task actions; a one-task planner refuses it."""
    workdir, _, config, data, loaded = run
    model, variables, _ = evaluation_variables(config, data, workdir)
    classifier, _ = readouts.fit_task_classifier(data.train, data.val, config.eval.ridge_alphas)
    test = data.test
    np.testing.assert_allclose(loaded.task_classifier.log_probs(test.obs[:, 0], test.obs[:, -1]),
                               classifier.log_probs(test.obs[:, 0], test.obs[:, -1]), atol=1e-6)  # fmt: skip
    np.testing.assert_array_equal(loaded.task_actions, readouts.task_actions(data.train))
    for k in (1, 2):
        reference = plan(model, variables, test.obs[:, 0], test.obs[:, -1], horizon=3, beam_size=3,
                         task_log_probs=classifier.log_probs(test.obs[:, 0], test.obs[:, -1]),
                         task_actions=jnp.asarray(readouts.task_actions(data.train)), task_top_k=k)  # fmt: skip
        result = loaded.with_options(task_top_k=k)(test.obs[:, 0], test.obs[:, -1], beam_size=3)
        np.testing.assert_array_equal(result.beams.actions, reference.beams.actions)
        np.testing.assert_allclose(result.beams.score, reference.beams.score, rtol=1e-5)
        if k == 1:  # the hard constraint: every planned action belongs to the predicted task
            predicted = np.asarray(classifier.log_probs(test.obs[:, 0], test.obs[:, -1])).argmax(1)
            assert np.take_along_axis(np.asarray(loaded.task_actions)[predicted], np.asarray(result.actions), 1).all()
    with pytest.raises(ValueError, match="no task classifier"):
        loaded.replace(task_classifier=None, task_actions=None)(test.obs[:, 0], test.obs[:, -1], task_top_k=1)


def test_planner_runs_inside_the_users_jit_closed_over_or_as_an_argument(run):
    _, _, _, data, loaded = run
    start, goal = data.test.obs[:6, 0], data.test.obs[:6, -1]
    direct = loaded(start, goal, beam_size=3)
    closed = jax.jit(lambda o, g: loaded(o, g, beam_size=3))(start, goal)
    argument = jax.jit(lambda p, o, g: p(o, g, beam_size=3))(loaded, start, goal)
    for result in (closed, argument):
        np.testing.assert_array_equal(result.beams.actions, direct.beams.actions)
        np.testing.assert_allclose(result.beams.score, direct.beams.score, rtol=1e-6)
    one = loaded(start[2], goal[2], beam_size=3)  # one pair: the batch's row, without the batch axis
    assert one.actions.shape == (3,) and one.beams.actions.shape == (3, 3) and one.valid.shape == ()
    np.testing.assert_array_equal(one.beams.actions, direct.beams.actions[2])
    assert loaded.names(one.actions) == [data.train.action_names[a] for a in np.asarray(direct.actions[2])]
    assert loaded.names(one.actions[0]) == loaded.action_names[int(one.actions[0])]
    with pytest.raises(ValueError, match=r"must both be \(16,\) \(one problem\) or \[B, \*\(16,\)\]"):
        loaded(start[:, :8], goal[:, :8])


def test_search_options_chosen_on_validation_are_the_defaults(run, tmp_path):
    """A results file of the loaded checkpoint's step (results.json, results_latest.json) sets the defaults (beam,
    bound, prior weight); of another step it is ignored; call arguments override the defaults, math.inf and 0.0
    turning the bound and the prior off."""
    workdir, _, config, data, _ = run
    copy = tmp_path / "run"
    shutil.copytree(workdir, copy)
    model, variables, step = evaluation_variables(config, data, workdir)
    chosen = {"beam_size": 3, "prior_weight": 0.5, "max_discrepancy": 1.0}
    (copy / "results.json").write_text(json.dumps({"checkpoint": {"which": "best", "step": step},
                                                   "chosen_on_validation": chosen}))  # fmt: skip
    loaded = plate_jax.load_planner(copy)
    assert loaded.options == planner.SearchOptions(beam_size=3, max_discrepancy=1.0, prior_weight=0.5)
    start, goal, prior = data.test.obs[:, 0], data.test.obs[:, -1], jnp.asarray(loaded.log_prior)
    expected = plan(model, variables, start, goal, horizon=3, beam_size=3, max_discrepancy=1.0, log_prior=prior,
                    prior_weight=0.5)  # fmt: skip
    np.testing.assert_array_equal(loaded(start, goal).beams.actions, expected.beams.actions)
    np.testing.assert_array_equal(loaded(start, goal).score, expected.score)
    off = plan(model, variables, start, goal, horizon=3, beam_size=3)
    np.testing.assert_array_equal(loaded(start, goal, max_discrepancy=math.inf, prior_weight=0.0).score, off.score)
    assert loaded.with_options(beam_size=1).options.beam_size == 1
    (copy / "results.json").rename(copy / "results_latest.json")  # evaluate.py --checkpoint latest, the same step
    assert plate_jax.load_planner(copy).options == loaded.options
    (copy / "results_latest.json").write_text(json.dumps({"checkpoint": {"step": step + 1},
                                                          "chosen_on_validation": chosen}))  # fmt: skip
    assert plate_jax.load_planner(copy).options == planner.SearchOptions()


def fake_data(num_actions=10, obs_dim=16, horizon=3, n=6) -> Datasets:
    """A planning set standing in for a dataset: names, observations and plans, for planner.record."""
    actions = np.arange(n * horizon).reshape(n, horizon) % num_actions
    train = PlanningSet(
        obs=np.zeros((n, horizon + 1, obs_dim), np.float32),
        actions=actions.astype(np.int32),
        task=np.zeros(n, np.int32),
        video=np.zeros(n, np.int32),
        action_names=tuple(f"step {i}" for i in range(num_actions)),
        task_names=("task",),
        video_names=("video",),
    )
    return Datasets(train, train, train, LoadReport())


def test_several_seeds_load_as_their_ensemble_or_one_seed(cache_dir, tmp_path):
    config = tiny_config(cache_dir, **{"train.num_seeds": 2, "model.plate.num_layers": 1})
    model = make_model(config, 10)
    states = jax.jit(lambda: create_train_states(config, model, (16,), np.float32))()  # jitted: seconds faster
    states = states.replace(step=jnp.full(2, 7))  # as trained to step 7
    checkpoints = Checkpoints(tmp_path / "checkpoints")
    checkpoints.save(7, states, 0.5)
    checkpoints.close()
    planner.record(config, tmp_path, fake_data())
    start, goal = OBS[:, 0].repeat(2, -1), OBS[:, -1].repeat(2, -1)  # [5, 16]

    ensemble = plate_jax.load_planner(tmp_path)
    assert isinstance(ensemble.model, Ensemble) and ensemble.step == 7
    expected = plan(Ensemble(model), {"params": states.params}, start, goal, horizon=3, beam_size=3)
    np.testing.assert_array_equal(ensemble(start, goal, beam_size=3).beams.actions, expected.beams.actions)
    np.testing.assert_allclose(ensemble(start, goal, beam_size=3).score, expected.score, rtol=1e-6)
    scores = []
    for s in range(2):
        one = plate_jax.load_planner(tmp_path, seed=s)
        alone = plan(model, {"params": seed_slice(states.params, s)}, start, goal, horizon=3, beam_size=3)
        np.testing.assert_allclose(one(start, goal, beam_size=3).beams.score, alone.beams.score, rtol=1e-6)
        scores.append(np.asarray(alone.score))
    assert not np.allclose(*scores)  # the seeds differ: seed s is really seed s
    with pytest.raises(ValueError, match=r"seed must be None \(all 2 seeds as an ensemble\) or in \[0, 2\), got 2"):
        plate_jax.load_planner(tmp_path, seed=2)


def test_missing_or_mismatched_records_are_refused(run, tmp_path):
    workdir = run[0]
    with pytest.raises(FileNotFoundError, match="holds no recorded planner"):
        plate_jax.load_planner(tmp_path)
    copy = tmp_path / "run"
    shutil.copytree(workdir, copy)
    spec = json.loads((copy / "planner.json").read_text())
    spec["model"]["plate"]["d_model"] = 32
    (copy / "planner.json").write_text(json.dumps(spec))
    with pytest.raises(ValueError, match=r"does not fit .*planner.json: .*checkpoint \(\d+, 16\), model \(\d+, 32\)"):
        plate_jax.load_planner(copy)


def readme_example() -> tuple[str, str]:
    """The README's planner example: its training command (bash) and its planning script (python)."""
    text = (ROOT / "README.md").read_text()
    example = re.search(r"<!-- planner-example -->(.*?)<!-- /planner-example -->", text, re.S).group(1)
    (bash,) = re.findall(r"```bash\n(.*?)```", example, re.S)
    (python,) = re.findall(r"```python\n(.*?)```", example, re.S)
    return bash, python


def test_readme_example_trains_then_plans_in_a_new_process(tmp_path):
    """The README's commands as a user types them, in a fresh folder: train, then plan in a new process inside its
    own jit. Its printed plans are those of the planner loaded here, the NaN pair marked invalid."""
    bash, python = readme_example()
    for name in ("train.py", "configs"):
        (tmp_path / name).symlink_to(ROOT / name)
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    env["JAX_PLATFORMS"] = "cpu"
    env.pop("XLA_FLAGS", None)
    trained = subprocess.run(["bash", "-c", f"set -e\n{bash}"], cwd=tmp_path, env=env, capture_output=True,
                             text=True, timeout=300)  # fmt: skip
    assert trained.returncode == 0, trained.stderr[-3000:]
    (tmp_path / "plan.py").write_text(python)
    planned = subprocess.run([sys.executable, "plan.py"], cwd=tmp_path, env=env, capture_output=True, text=True,
                             timeout=300)  # fmt: skip
    assert planned.returncode == 0, planned.stderr[-3000:]

    loaded = plate_jax.load_planner(tmp_path / "workdirs" / "tiny")
    rng = np.random.default_rng(0)
    obs_start, obs_goal = rng.normal(size=(2, 4, *loaded.obs_shape)).astype(np.float32)
    obs_goal[3, 0] = np.nan
    result = loaded(obs_start, obs_goal, beam_size=3)
    assert result.valid.tolist() == [True, True, True, False]
    lines = planned.stdout.strip().splitlines()
    assert len(lines) == 4 and lines[3].startswith("False -inf ")
    for line, names, score, ok in zip(lines, loaded.names(result.actions), result.score.tolist(),
                                      result.valid.tolist(), strict=True):  # fmt: skip
        assert line == f"{ok} {score:.4f} " + " -> ".join(names)


# B: invalid observations


@pytest.mark.parametrize("kind", ["plate", "ddn"])
def test_non_finite_or_huge_observations_are_marked_invalid(kind):
    """NaN, inf or 1e30 anywhere in o_1 or o_g: valid False, score and log_prob -inf (every beam's too); the other
    rows are planned exactly as they are alone; the same under jit."""
    model = MODEL if kind == "plate" else DDN(num_actions=3, hidden=16)
    params = init(model)
    start, goal = np.array(OBS[:, 0]), np.array(OBS[:, -1])
    start[1, 2], start[2, 0], goal[3, :], goal[4, 5] = np.nan, np.inf, 1e30, -np.inf
    for result in (plan(model, params, start, goal, horizon=3, beam_size=4),
                   jax.jit(lambda o, g: plan(model, params, o, g, horizon=3, beam_size=4))(start, goal)):  # fmt: skip
        assert result.valid.tolist() == [True, False, False, False, False]
        assert np.isneginf(result.score[1:]).all() and np.isneginf(result.log_prob[1:]).all()
        assert np.isneginf(result.beams.score[1:]).all() and np.isneginf(result.beams.log_prob[1:]).all()
        alone = plan(model, params, start[:1], goal[:1], horizon=3, beam_size=4)
        np.testing.assert_array_equal(result.beams.actions[0], alone.beams.actions[0])
        np.testing.assert_allclose(result.beams.score[0], alone.beams.score[0], rtol=1e-6)
        assert bool(alone.valid[0]) and np.isfinite(alone.beams.score).all()
    huge = np.full((1, 8), 1e30, np.float32)  # finite, but the network overflows: NaN scores before the mask
    assert not bool(plan(model, params, huge, huge, horizon=3).valid[0])


def test_integer_observations_are_always_valid():
    model = DDN(num_actions=3, hidden=16)
    params = init(model)
    images = np.arange(40, dtype=np.uint8).reshape(5, 8)
    assert plan(model, params, images, images[::-1], horizon=3, beam_size=2).valid.tolist() == [True] * 5


def test_the_loaded_planner_marks_a_broken_observation_invalid(run):
    _, _, _, data, loaded = run
    for bad in (np.nan, np.inf, 1e30):
        start = np.array(data.test.obs[0, 0])
        start[3] = bad
        result = loaded(start, data.test.obs[0, -1], beam_size=3)
        assert not bool(result.valid) and float(result.score) == -np.inf and float(result.log_prob) == -np.inf


# C: out-of-range search options


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"beam_size": 0}, "beam_size must be an int >= 1, got 0"),
        ({"beam_size": -2}, "beam_size must be an int >= 1, got -2"),
        ({"beam_size": 2.0}, "beam_size must be an int >= 1, got 2.0"),
        ({"horizon": 0}, "horizon must be an int >= 1, got 0"),
        ({"horizon": -1}, "horizon must be an int >= 1, got -1"),
        ({"max_discrepancy": -0.5}, r"max_discrepancy must be None \(off\) or a number of nats >= 0, got -0.5"),
        ({"max_discrepancy": float("nan")}, r"max_discrepancy must be None \(off\) or a number of nats >= 0, got nan"),
    ],
)
def test_out_of_range_search_options_are_refused_naming_the_argument(options, message):
    params = init(MODEL)
    call = {"horizon": 3, **options}
    with pytest.raises(ValueError, match=message):
        plan(MODEL, params, OBS[:, 0], OBS[:, -1], **call)
    step = lambda states, prev, index, carry: (jnp.zeros((len(prev), 3)), jnp.zeros((len(prev), 3, 1)), carry)  # noqa: E731
    with pytest.raises(ValueError, match=message):
        beam_search(step, jnp.zeros(1), None, **{"beam_size": 2, **call})


def test_the_edges_of_the_ranges_are_accepted():
    """beam_size 1 and horizon 1 plan; max_discrepancy 0 keeps only each step's best action: greedy."""
    params = init(MODEL)
    greedy = plan(MODEL, params, OBS[:, 0], OBS[:, -1], horizon=3, beam_size=1)
    bounded = plan(MODEL, params, OBS[:, 0], OBS[:, -1], horizon=3, beam_size=3, max_discrepancy=0.0)
    np.testing.assert_array_equal(bounded.actions, greedy.actions)
    assert np.isneginf(bounded.beams.score[:, 1:]).all()  # nothing else survives a bound of 0
    assert plan(MODEL, params, OBS[:, 0], OBS[:, -1], horizon=1).actions.shape == (5, 1)


def test_a_prior_of_the_wrong_shape_is_refused():
    with pytest.raises(ValueError, match=r"log_prior must be \[V\+1, V\] = \(4, 3\) .* got \(3, 3\)"):
        plan(MODEL, init(MODEL), OBS[:, 0], OBS[:, -1], horizon=3, log_prior=jnp.zeros((3, 3)), prior_weight=1.0)
