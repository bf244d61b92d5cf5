"""A run's record of its config: WORKDIR/config.json, written by training and checked on resume and evaluation."""

from __future__ import annotations

import json
from pathlib import Path

import jax
import ml_collections

# Fields that may change between a run and its resume: its length, and how it is spread over devices and processes.
RESUMABLE = (
    "train.num_epochs",
    "train.num_devices",
    "distributed.coordinator_address",
    "distributed.num_processes",
    "distributed.process_id",
)
# What the checkpoint's shapes and meaning depend on: evaluation refuses a config that changes them.
MODEL_FIELDS = ("model.", "data.horizon")


def record_config(config: ml_collections.ConfigDict, workdir: Path) -> None:
    """Write config.json (process 0); a workdir trained with another config (RESUMABLE fields aside) is refused."""
    path = workdir / "config.json"
    if path.exists():
        differ = differences(json.loads(path.read_text()), config, path, ignore=RESUMABLE)
        if differ:
            raise ValueError(f"{workdir} holds a run with a different config: {'; '.join(differ)}; use a new --workdir")
    if jax.process_index() == 0:
        path.write_text(config.to_json(indent=2) + "\n")


def check_model(config: ml_collections.ConfigDict, workdir: Path) -> None:
    """The workdir holds a training run whose model (MODEL_FIELDS) this config describes."""
    path = workdir / "config.json"
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: {workdir} holds no training run (train first with train.py)")
    differ = differences(json.loads(path.read_text()), config, path, only=MODEL_FIELDS)
    if differ:
        raise ValueError("the config does not match the checkpoint's model: " + "; ".join(differ))


def differences(
    saved: dict, config: ml_collections.ConfigDict, path: Path, *, only: tuple[str, ...] = (), ignore=()
) -> list[str]:
    """'config.FIELD=VALUE but PATH has SAVED' for each field (dotted name) that differs, limited to names starting
    with one of `only` (all when empty) and leaving out `ignore`."""
    saved, current = _flatten(saved), _flatten(json.loads(config.to_json()))
    names = [name for name in dict.fromkeys([*current, *saved]) if name not in ignore]
    return [
        f"config.{name}={current.get(name)!r} but {path} has {saved.get(name)!r}"
        for name in names
        if (not only or name.startswith(only)) and current.get(name) != saved.get(name)
    ]


def _flatten(tree: dict, prefix: str = "") -> dict[str, object]:
    flat = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat
