"""evaluate(config, workdir): every planner on the test split -> WORKDIR/results.json, results.md and figures/.

One module per table, as big_vision's evaluators: feature_worlds (Table I: planning from video features) and
reaching (Table II: the simulated UR5 in closed loop). This module loads the data once, restores the trained planner,
trains (or resumes) the DDN baseline with the same loop, and hands them to the table of the config's data source.
"""

from __future__ import annotations

import json
from pathlib import Path

import ml_collections

from plate_jax import planning
from plate_jax.checkpointing import Checkpoints
from plate_jax.data import Datasets, load_datasets
from plate_jax.evaluation import feature_worlds, predictions, protocols, reaching
from plate_jax.models import Trained, make_model
from plate_jax.reports import checkpoint_suffix, tables
from plate_jax.steps import TrainState, create_train_states, first_step, unstack
from plate_jax.training import train_and_evaluate
from plate_jax.workdir import check_model, check_split, recorded_config


def evaluate(
    config: ml_collections.ConfigDict, workdir: str | Path, checkpoint: str | int = "best", protocol: str = "plate"
) -> dict:
    """Table I or II for the run in workdir at `checkpoint` ('best', 'latest' or a step), on the split it was trained
    on: results.json's content (another checkpoint's file is named by reports.checkpoint_suffix). Table I is also
    printed under `protocol` (evaluation.protocols) and written as results_PROTOCOL.md when it is not plate's."""
    workdir = Path(workdir)
    protocols.check(protocol)
    if protocol != "plate" and config.data.source == "ur5":
        raise ValueError(f"--protocol {protocol} is for Table I (feature worlds); the UR5 table has none")
    check_eval(config.eval)
    check_model(config, workdir)  # before the data load, which can take a minute
    data = load_datasets(config.data)
    print(data.report)
    model = make_model(config, data.train.num_actions)
    state = restore(config, model, data, workdir, checkpoint)
    check_split(data, workdir)
    plate = trained(model, state)
    ddn = trained_ddn(config, workdir / "ddn", data) if config.eval.ddn else None
    results = write_table(config, workdir, data, plate, ddn, checkpoint)
    if protocol != "plate":  # Table I only: refused above for the UR5 source
        _protocol_table(workdir, checkpoint, protocol)
    return results


def write_table(
    config: ml_collections.ConfigDict, workdir: Path, data: Datasets, plate: Trained, ddn: Trained | None, checkpoint
) -> dict:
    """Table II (the UR5 source) or Table I of the trained planners, written into workdir: results.json's content."""
    table = reaching if config.data.source == "ur5" else feature_worlds
    return table.run(config, workdir, data, plate, ddn, checkpoint)


def rescore(workdir: str | Path, checkpoint: str | int = "best", protocol: str = "plate") -> dict:
    """Every metric of Table I again from WORKDIR/predictions.npz alone (no data, no model), printed (under
    `protocol`), and checked against the results.json that evaluate wrote beside it: returns the recomputed results
    and raises a ValueError naming the values that differ."""
    workdir, suffix = Path(workdir), checkpoint_suffix(checkpoint)
    protocols.check(protocol)
    saved = predictions.read(workdir / f"predictions{suffix}.npz")
    results = json.loads(json.dumps(feature_worlds.score(saved)))
    print(tables.table_i(results) if protocol == "plate" else protocols.table(saved, protocol))
    recorded_path = workdir / f"results{suffix}.json"
    if recorded_path.is_file():
        differences = _differences(results, json.loads(recorded_path.read_text()), "results")
        if differences:
            raise ValueError(f"{len(differences)} values differ from {recorded_path}: " + "; ".join(differences[:5]))
        print(f"every number of {recorded_path} reproduced from {workdir / f'predictions{suffix}.npz'}")
    return results


def _protocol_table(workdir: Path, checkpoint: str | int, protocol: str) -> None:
    suffix = checkpoint_suffix(checkpoint)
    table = protocols.table(predictions.read(workdir / f"predictions{suffix}.npz"), protocol)
    (workdir / f"results{suffix}_{protocol}.md").write_text(table)
    print(table)


def _differences(a, b, where: str) -> list[str]:
    """Where two JSON values differ (exactly: a rescore recomputes the same floats)."""
    if isinstance(a, dict) and isinstance(b, dict):
        keys = list(dict.fromkeys([*a, *b]))
        return [d for key in keys for d in _differences(a.get(key), b.get(key), f"{where}.{key}")]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True)) for d in _differences(x, y, f"{where}[{i}]")]
    return [] if a == b or (a != a and b != b) else [f"{where}: {a!r} against {b!r}"]


def check_eval(e: ml_collections.ConfigDict) -> None:
    """The search settings config.eval sweeps, checked before any work: a ValueError naming the field."""
    if not e.beam_sizes:
        raise ValueError("config.eval.beam_sizes must list at least one beam size")
    for beam_size in e.beam_sizes:
        try:
            planning.check_search(horizon=1, beam_size=beam_size)
        except ValueError as error:
            raise ValueError(f"config.eval.beam_sizes: {error}") from None
    for bound in e.max_discrepancies:
        try:
            planning.check_search(horizon=1, beam_size=1, max_discrepancy=bound)
        except ValueError as error:
            raise ValueError(f"config.eval.max_discrepancies: {error}") from None
    if any(not weight >= 0 for weight in e.prior_weights):
        raise ValueError(f"config.eval.prior_weights must be numbers >= 0, got {tuple(e.prior_weights)}")


def restore(config, model, data: Datasets, workdir: Path, checkpoint: str | int) -> TrainState:
    """The train states ([S, ...] for several seeds) of `checkpoint` ('best', 'latest' or a step) in workdir. A run
    trained with train.ema_decay plans with its moving average; evaluated with train.ema_decay 0, the average is
    dropped and the trained parameters plan: the same run without the average."""
    check_model(config, workdir)
    trained = config.copy_and_resolve_references()
    trained.train.ema_decay = recorded_config(workdir).train.ema_decay
    if config.train.ema_decay and not trained.train.ema_decay:
        raise ValueError(f"{workdir} was trained without train.ema_decay, so it holds no moving average to plan with: "
                         "evaluate it with train.ema_decay = 0")  # fmt: skip
    target = create_train_states(trained, model, data.train.obs_shape, data.train.obs.dtype)
    checkpoints = Checkpoints(workdir / "checkpoints", reader=True)
    try:
        states = checkpoints.restore(checkpoint, target)
    finally:
        checkpoints.close()
    return states if config.train.ema_decay else states.replace(ema_params=None)


def trained_ddn(config: ml_collections.ConfigDict, workdir: Path, data: Datasets) -> Trained:
    """The DDN baseline's best checkpoint on the same data, trained (or resumed) by train_and_evaluate into workdir."""
    ddn_config = ml_collections.ConfigDict(config.to_dict())
    ddn_config.model.kind = "ddn"
    ddn_config.eval.ddn = False
    ddn_config.train.action_dropout = 0.0  # DDN is fed no previous actions
    if not (workdir / "train_results.json").exists():
        print(f"training the DDN baseline into {workdir}")
        train_and_evaluate(ddn_config, workdir, data)
    model = make_model(ddn_config, data.train.num_actions)
    state = restore(ddn_config, model, data, workdir, "best")
    return trained(model, state)


def trained(model, states: TrainState) -> Trained:
    """The planner, each seed's variables and the step of restored train states."""
    return Trained(model, [{"params": state.planning_params} for state in unstack(states)], first_step(states))
