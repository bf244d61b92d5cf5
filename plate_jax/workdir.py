"""A run's workdir: the record of its config and its data split (WORKDIR/config.json and split.json, written by
training and checked on resume and evaluation), and the lock a training holds on it (WORKDIR/.lock)."""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import jax
import ml_collections

from plate_jax.config import base_config

# Fields that may change between a run and its resume: its length, and how it is spread over devices, processes
# and seed chunks.
RESUMABLE = (
    "train.num_epochs",
    "train.num_devices",
    "train.seed_chunk",
    "distributed.coordinator_address",
    "distributed.num_processes",
    "distributed.process_id",
)


def model_fields(kind: str) -> tuple[str, ...]:
    """What the shapes and meaning of a checkpoint of model.kind `kind` depend on (its own block, the shared encoder,
    the horizon): evaluation refuses a config that changes them."""
    return ("model.kind", "model.encoder.", f"model.{kind}.", "data.horizon")


class WorkdirBusy(RuntimeError):
    """Another training run holds the workdir (workdir_lock)."""


@contextlib.contextmanager
def workdir_lock(workdir: Path) -> Iterator[None]:
    """Hold WORKDIR/.lock, an exclusive flock recording its holder (process 0 only): a second run on the workdir
    fails at once with WorkdirBusy. The kernel releases it when the holder exits, so a killed run's file blocks
    nothing."""
    if jax.process_index() != 0:
        yield
        return
    with (workdir / ".lock").open("a+") as file:
        try:
            fcntl.flock(file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            file.seek(0)
            holder = file.read().strip() or "a process that has not recorded itself yet"
            raise WorkdirBusy(
                f"{workdir} is in use by another training run ({holder}); wait for it to end or use another --workdir"
            ) from None
        file.truncate(0)
        file.write(f"pid {os.getpid()} on host {socket.gethostname()}, started {time.strftime('%Y-%m-%d %H:%M:%S %Z')}")
        file.flush()
        yield


def record_config(config: ml_collections.ConfigDict, workdir: Path) -> None:
    """Write config.json (process 0); a workdir trained with another config (RESUMABLE fields aside) is refused."""
    path = workdir / "config.json"
    if path.exists():
        differ = differences(_saved_config(workdir)[1], config, path, ignore=RESUMABLE)
        if differ:
            raise ValueError(f"{workdir} holds a run with a different config: {'; '.join(differ)}; use a new --workdir")
    if jax.process_index() == 0:
        path.write_text(config.to_json(indent=2) + "\n")


def recorded_config(workdir: Path) -> ml_collections.ConfigDict:
    """The config the run in workdir was trained with (config.json; its lists read back as the tuples they were)."""

    def tuples(x):
        if isinstance(x, dict):
            return {key: tuples(value) for key, value in x.items()}
        return tuple(x) if isinstance(x, list) else x

    return ml_collections.ConfigDict(tuples(_saved_config(workdir)[1]))


def _saved_config(workdir: Path) -> tuple[Path, dict]:
    """workdir/config.json and what it holds, or an error naming the file. A field added to the config after the run
    was recorded reads as its default (base_config), which leaves what older runs did unchanged."""
    path = workdir / "config.json"
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: {workdir} holds no training run (train first with train.py)")
    try:
        saved = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{path} is not valid JSON ({error}): it should be the config train.py wrote") from None
    return path, _with_new_fields(saved, json.loads(base_config().to_json()))


def _with_new_fields(saved: dict, defaults: dict) -> dict:
    """`saved` with the fields of `defaults` that it lacks, at every level of nesting."""
    merged = dict(saved)
    for key, default in defaults.items():
        if key not in saved:
            merged[key] = default
        elif isinstance(default, dict) and isinstance(saved[key], dict):
            merged[key] = _with_new_fields(saved[key], default)
    return merged


def check_model(config: ml_collections.ConfigDict, workdir: Path) -> None:
    """The workdir holds a training run whose model (model_fields) this config describes."""
    path, saved = _saved_config(workdir)
    differ = differences(saved, config, path, only=model_fields(config.model.kind))
    if differ:
        raise ValueError("the config does not match the checkpoint's model: " + "; ".join(differ))


def record_split(data, workdir: Path) -> None:
    """Write split.json, the video names of train, validation and test (process 0); on resume, check them."""
    path = workdir / "split.json"
    if path.exists():
        check_split(data, workdir)
    elif jax.process_index() == 0:
        path.write_text(json.dumps(split_record(data), indent=1) + "\n")


def check_split(data, workdir: Path) -> None:
    """The datasets hold the videos of the split the run in workdir was trained on, in the same parts."""
    path = workdir / "split.json"
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: {workdir} records no data split (train first with train.py)")
    saved, current = json.loads(path.read_text()), split_record(data)
    changes = []
    for part in ("train", "val", "test"):
        added, missing = set(current[part]) - set(saved[part]), set(saved[part]) - set(current[part])
        changes += [f"{part} gains {len(added)} videos ({', '.join(sorted(added)[:3])})"] if added else []
        changes += [f"{part} loses {len(missing)} videos ({', '.join(sorted(missing)[:3])})"] if missing else []
    if changes:
        raise ValueError(
            f"the data does not give the split {path} records: {'; '.join(changes)}. Evaluate with the data config "
            "of training (config.data: split, split_seed, fractions, files, features) and its feature files"
        )


def split_record(data) -> dict[str, list[str]]:
    """The sorted names of the videos each part's windows come from."""
    parts = {part: getattr(data, part) for part in ("train", "val", "test")}
    return {part: sorted({windows.video_names[i] for i in windows.video.tolist()}) for part, windows in parts.items()}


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
