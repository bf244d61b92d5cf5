"""A trained planner anyone can load: load_planner(workdir) -> Planner, with no dataset.

Training (training.train_and_evaluate, process 0) records what planning needs beside the checkpoint, as JSON and .npz
(never pickle):
    WORKDIR/planner.json        the model config block, num_actions, the horizon, the number of seeds, the
                                observations' shape and dtype, and the vocabulary's step names (action id -> name)
    WORKDIR/planner_prior.npz   log_prior [V+1, V]: planning.transition_log_prior of the training plans, the prior
                                evaluate.py uses
    WORKDIR/planner_tasks.npz   with several tasks: the task classifier of (o_1, o_g) evaluate.py fits
                                (readouts.fit_task_classifier) and each task's actions (readouts.task_actions), for
                                task-aware search (task_top_k)
The parameters come from the checkpoint (checkpointing.Checkpoints.read), checked against the shapes the recorded
model config gives. The search options default to those evaluate.py chose on validation for the same checkpoint
step (chosen_on_validation in WORKDIR/results.json, or results_latest.json / results_stepN.json for another
checkpoint): the largest beam, the prior weight and the discrepancy bound, evaluate.py's row "PlaTe, beam K,
discrepancy <= D + prior"; without one, greedy (beam 1), no prior, no discrepancy constraint. Task-aware search is
off by default (task_top_k 0), as in that row.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import flax.struct
import jax
import jax.numpy as jnp
import ml_collections
import numpy as np

from plate_jax import planning
from plate_jax.checkpointing import Checkpoints
from plate_jax.models import Ensemble, make_model
from plate_jax.readouts import Readout, TaskClassifier, fit_task_classifier, task_actions
from plate_jax.reports import checkpoint_suffix

SPEC, PRIOR, TASKS = "planner.json", "planner_prior.npz", "planner_tasks.npz"
FORMAT = 1


@dataclasses.dataclass(frozen=True)
class SearchOptions:
    """Planner's default search options (see planning.beam_search and planning.plan): max_discrepancy None is off,
    prior_weight 0 no prior, task_top_k 0 task-blind (k > 0: the k likeliest tasks of the task classifier)."""

    beam_size: int = 1
    max_discrepancy: float | None = None
    prior_weight: float = 0.0
    task_top_k: int = 0


@flax.struct.dataclass
class Planner:
    """A trained planner: call it on observations to get a planning.Plan. A pytree (its variables and prior are the
    leaves; the rest is static), so it can be passed into the user's jax.jit as an argument, or closed over.

    planner(obs_start, obs_goal) plans `horizon` actions from o_1 to o_g:
        obs_start, obs_goal  [*obs_shape] for one problem, or [B, *obs_shape] for a batch (the same shape both)
        returns a Plan with the same leading axes: actions [T] or [B, T] (ids into action_names), score and
        log_prob [] or [B], states [T+1, S] or [B, T+1, S], beams (K more), valid [] or [B] bool (False: a non-finite
        observation or plan; score -inf, actions meaningless).
    """

    model: object = flax.struct.field(pytree_node=False)  # PlanningTransformer, DDN, or Ensemble of several seeds
    variables: dict  # {"params": ...}, with a leading seed axis for an Ensemble
    log_prior: jax.Array  # [V+1, V] log P(a_t | a_{t-1}) of the training plans, the last row P(a_1)
    action_names: tuple[str, ...] = flax.struct.field(pytree_node=False)  # action id -> the vocabulary's step name
    options: SearchOptions = flax.struct.field(pytree_node=False)
    horizon: int = flax.struct.field(pytree_node=False)  # T, the trained horizon
    obs_shape: tuple[int, ...] = flax.struct.field(pytree_node=False)
    obs_dtype: str = flax.struct.field(pytree_node=False)  # the training observations' dtype (float32, uint8)
    step: int = flax.struct.field(pytree_node=False)  # the checkpoint's training step
    task_classifier: TaskClassifier | None = None  # p(task | o_1, o_g); None for a world of one task
    task_actions: jax.Array | None = None  # [C, V] bool: the actions of each task's training plans

    def __call__(
        self,
        obs_start,
        obs_goal,
        *,
        beam_size: int | None = None,
        max_discrepancy: float | None = None,
        prior_weight: float | jax.Array | None = None,
        task_top_k: int | None = None,
        horizon: int | None = None,
    ) -> planning.Plan:
        """The plan from obs_start to obs_goal (see the class). Each option left None is the planner's (`options`,
        `horizon`); max_discrepancy=math.inf turns a recorded bound off, prior_weight=0.0 the prior and
        task_top_k=0 task-aware search."""
        o = self.options
        beam_size = o.beam_size if beam_size is None else beam_size
        max_discrepancy = o.max_discrepancy if max_discrepancy is None else max_discrepancy
        max_discrepancy = None if max_discrepancy == float("inf") else max_discrepancy
        prior_weight = o.prior_weight if prior_weight is None else prior_weight
        task_top_k = o.task_top_k if task_top_k is None else task_top_k
        no_prior = isinstance(prior_weight, int | float) and prior_weight == 0  # as evaluation plans without one
        obs_start, obs_goal = jnp.asarray(obs_start), jnp.asarray(obs_goal)
        single = obs_start.shape == self.obs_shape
        if obs_start.shape != obs_goal.shape or obs_start.shape[0 if single else 1 :] != self.obs_shape:
            raise ValueError(
                f"obs_start {obs_start.shape} and obs_goal {obs_goal.shape} must both be {self.obs_shape} (one "
                f"problem) or [B, *{self.obs_shape}] (a batch), the trained observations' shape"
            )
        obs_start, obs_goal = (obs_start[None], obs_goal[None]) if single else (obs_start, obs_goal)
        search = {} if max_discrepancy is None else {"max_discrepancy": max_discrepancy}
        if not no_prior:
            search.update(log_prior=self.log_prior, prior_weight=prior_weight)
        if task_top_k:
            if self.task_classifier is None:
                raise ValueError("task_top_k: this planner has no task classifier (its training set has one task)")
            search.update(task_log_probs=self.task_classifier.log_probs(obs_start, obs_goal),
                          task_actions=self.task_actions, task_top_k=task_top_k)  # fmt: skip
        result = planning.plan(  # options at their defaults are left out: plan's compiled form for them is reused
            self.model,
            self.variables,
            obs_start,
            obs_goal,
            horizon=self.horizon if horizon is None else horizon,
            beam_size=beam_size,
            **search,
        )
        return jax.tree.map(lambda x: x[0], result) if single else result

    @property
    def num_actions(self) -> int:
        return len(self.action_names)

    def with_options(self, **options) -> Planner:
        """This planner with other default search options (SearchOptions' fields)."""
        return self.replace(options=dataclasses.replace(self.options, **options))

    def names(self, actions) -> str | list:
        """The step names of plans (host side): an id -> its name, actions [T] -> T names, [B, T] -> B lists."""
        actions = np.asarray(actions)
        if actions.ndim == 0:
            return self.action_names[actions]
        if actions.ndim == 1:
            return [self.action_names[a] for a in actions]
        return [self.names(row) for row in actions]


def record(config: ml_collections.ConfigDict, workdir: str | Path, data) -> None:
    """Write WORKDIR/planner.json, planner_prior.npz and (several tasks) planner_tasks.npz from the config and the
    loaded datasets (data.train's step names, observations and plans; the task classifier's penalty is chosen on
    data.val); process 0 only. train_and_evaluate calls it; a run trained before it did can get them from
    `record(config, workdir, plate_jax.data.load_datasets(config.data))`."""
    if jax.process_index() != 0:
        return
    workdir, train = Path(workdir), data.train
    spec = {
        "format": FORMAT,
        "model": json.loads(config.model.to_json()),
        "horizon": int(config.data.horizon),
        "num_actions": int(train.num_actions),
        "num_seeds": int(config.train.num_seeds),
        "first_seed": int(config.seed),
        "obs_shape": [int(n) for n in train.obs_shape],
        "obs_dtype": str(train.obs.dtype),
        "action_names": list(train.action_names),
        "prior": {"file": PRIOR, "smoothing": 1.0},
    }
    prior = planning.transition_log_prior(train.actions, train.num_actions, smoothing=1.0)
    _write(workdir / PRIOR, lambda path: np.savez(path, log_prior=prior))
    if len(train.task_names) > 1:
        classifier, _ = fit_task_classifier(train, data.val, config.eval.ridge_alphas)
        r = classifier.readout
        arrays = {"mean": r.mean_I, "scale": r.scale_I, "kernel": r.params["kernel"], "bias": r.params["bias"],
                  "temperature": np.float64(classifier.temperature), "task_actions": task_actions(train)}  # fmt: skip
        _write(workdir / TASKS, lambda path: np.savez(path, **arrays))
        spec["tasks"] = {"file": TASKS, "names": list(train.task_names)}
    _write(workdir / SPEC, lambda path: path.write_text(json.dumps(spec, indent=2) + "\n"))


def load_planner(workdir: str | Path, checkpoint: str | int = "best", *, seed: int | None = None) -> Planner:
    """The trained planner of workdir at `checkpoint` ('best', 'latest' or a step), with no dataset.

    seed: with several seeds (train.num_seeds > 1), None loads them all as one ensemble planner (models.Ensemble:
    the seeds' action log-probabilities averaged at each step), an index 0..S-1 that seed alone. The default search
    options are those evaluate.py chose on validation for this checkpoint, else greedy with no prior and no
    discrepancy constraint (see the module docstring); Planner.with_options or the call's arguments change them.
    """
    workdir = Path(workdir)
    spec = read_spec(workdir)
    if spec["format"] != FORMAT:
        raise ValueError(f"{workdir / SPEC} has format {spec['format']}; this plate_jax reads format {FORMAT}")
    config = ml_collections.ConfigDict({"model": spec["model"], "data": {"horizon": spec["horizon"]}})
    member = make_model(config, spec["num_actions"])
    num_seeds, obs_shape, obs_dtype = spec["num_seeds"], tuple(spec["obs_shape"]), np.dtype(spec["obs_dtype"])
    if seed is not None and not 0 <= seed < num_seeds:
        raise ValueError(f"seed must be None (all {num_seeds} seeds as an ensemble) or in [0, {num_seeds}), got {seed}")
    if not (workdir / "checkpoints").is_dir():
        raise FileNotFoundError(f"{workdir / 'checkpoints'} not found: {workdir} holds no checkpoint")
    checkpoints = Checkpoints(workdir / "checkpoints", reader=True)
    try:
        saved = checkpoints.read(checkpoint)
    finally:
        checkpoints.close()
    params = saved["ema_params"] if saved.get("ema_params") else saved["params"]  # as TrainState.planning_params
    step = int(np.ravel(saved["step"])[0])
    _check_shapes(params, member, spec, obs_shape, obs_dtype, workdir, step)
    if num_seeds > 1 and seed is not None:
        model, params = member, jax.jit(lambda p: jax.tree.map(lambda x: x[seed], p))(params)  # one compile
    elif num_seeds > 1:
        model = Ensemble(member)
    else:
        model = member
    with np.load(workdir / spec["prior"]["file"]) as prior:
        log_prior = jnp.asarray(prior["log_prior"])
    classifier, allowed = _task_classifier(workdir, spec)
    return Planner(
        model=model,
        variables={"params": params},
        log_prior=log_prior,
        action_names=tuple(spec["action_names"]),
        options=chosen_options(workdir, step, checkpoint),
        horizon=spec["horizon"],
        obs_shape=obs_shape,
        obs_dtype=str(obs_dtype),
        step=step,
        task_classifier=classifier,
        task_actions=allowed,
    )


def _task_classifier(workdir: Path, spec: dict) -> tuple[TaskClassifier | None, jax.Array | None]:
    """The recorded task classifier and task actions; (None, None) for a run of one task."""
    if "tasks" not in spec:
        return None, None
    with np.load(workdir / spec["tasks"]["file"]) as saved:
        c = len(spec["tasks"]["names"])
        readout = Readout(saved["mean"], saved["scale"], {"kernel": saved["kernel"], "bias": saved["bias"]}, "ridge",
                          1, c)  # fmt: skip
        return TaskClassifier(readout, float(saved["temperature"])), jnp.asarray(saved["task_actions"])


def read_spec(workdir: Path) -> dict:
    path = workdir / SPEC
    if not path.exists():
        raise FileNotFoundError(
            f"{path} not found: {workdir} holds no recorded planner (train with train.py first; a run trained "
            "before planners were recorded gets one from plate_jax.planner.record(config, workdir, "
            "load_datasets(config.data)))"
        )
    return json.loads(path.read_text())


def chosen_options(workdir: Path, step: int, checkpoint: str | int = "best") -> SearchOptions:
    """The search options evaluate.py chose on validation for the checkpoint at `step`: from the results file it
    wrote for `checkpoint` (results.json for best, results_latest.json, results_stepN.json) or any other of its
    results files of that step; else the defaults (greedy, no prior, no discrepancy constraint)."""
    named = workdir / f"results{checkpoint_suffix(checkpoint)}.json"
    for path in dict.fromkeys([named, *sorted(workdir.glob("results*.json"))]):
        if not path.is_file():
            continue
        results = json.loads(path.read_text())
        chosen = results.get("chosen_on_validation")  # Table I's; Table II (UR5) chooses none
        if chosen is not None and results.get("checkpoint", {}).get("step") == step:
            return SearchOptions(int(chosen["beam_size"]), chosen["max_discrepancy"], float(chosen["prior_weight"]))
    return SearchOptions()


def _check_shapes(params, member, spec, obs_shape, obs_dtype, workdir: Path, step: int) -> None:
    """The checkpoint's parameters have the shapes the recorded model config gives (a seed axis first for several)."""
    horizon = spec["horizon"]
    obs = jax.ShapeDtypeStruct((1, horizon + 1, *obs_shape), obs_dtype)
    actions = jax.ShapeDtypeStruct((1, horizon), jnp.int32)
    expected = jax.eval_shape(member.init, jax.random.key(0), obs, actions)["params"]
    if spec["num_seeds"] > 1:
        expected = jax.tree.map(lambda x: jax.ShapeDtypeStruct((spec["num_seeds"], *x.shape), x.dtype), expected)

    def shapes(tree) -> dict[str, tuple]:
        return {jax.tree_util.keystr(path): tuple(x.shape) for path, x in jax.tree_util.tree_leaves_with_path(tree)}

    saved, wanted = shapes(params), shapes(expected)
    differences = [f"{k}: checkpoint {saved.get(k)}, model {v}" for k, v in wanted.items() if saved.get(k) != v]
    differences += [f"{k}: not in the model" for k in saved if k not in wanted]
    if differences:
        raise ValueError(
            f"the checkpoint at step {step} in {workdir / 'checkpoints'} does not fit {workdir / SPEC}: "
            + "; ".join(differences[:5])
        )


def _write(path: Path, write) -> None:
    """Write through a temporary file renamed into place, so a reader never sees half a file."""
    temporary = path.with_name(f".{path.name}.tmp{path.suffix}")
    write(temporary)
    os.replace(temporary, path)
