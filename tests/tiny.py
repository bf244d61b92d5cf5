"""A tiny synthetic-world config that trains in seconds, for the training and evaluation tests, and the results its
runs recorded (tests/golden)."""

import json
import math
import os
from pathlib import Path

from plate_jax.checkpointing import Checkpoints
from plate_jax.config import base_config

TINY = {
    "data.source": "synthetic",
    "data.world.num_tasks": 3,
    "data.world.num_actions": 10,
    "data.world.videos_per_task": 12,
    "data.features.feature_dim": 16,
    "model.plate.d_model": 16,
    "model.plate.num_layers": 2,
    "model.plate.num_heads": 2,
    "model.plate.mlp_dim": 32,
    "train.batch_size": 8,
    "train.num_epochs": 4,
    "train.eval_every": 2,
    "train.log_every": 3,
    "train.learning_rate": 1e-3,
}


def tiny_config(cache_dir, **overrides):
    """The base config with TINY and `overrides` (flattened "section.field" names) applied, locked."""
    config = base_config()
    config.update_from_flattened_dict({**TINY, "data.cache_dir": str(cache_dir), **overrides})
    config.lock()
    return config


def final_params(workdir):
    checkpoints = Checkpoints(Path(workdir) / "checkpoints")
    params = checkpoints.read("latest")["params"]
    checkpoints.close()
    return params


GOLDEN = Path(__file__).parent / "golden"


def assert_matches_golden(results: dict, name: str) -> None:
    """results equal tests/golden/NAME.json: the results file of a tiny run as recorded when the behaviour was last
    changed on purpose (floats to 1e-5 relative: XLA compiles for the host's CPU, and between two VMs the Platt-scaled
    ECE of tiny_table_i moved by 1.3e-6 relative with the code unchanged). To record new behaviour, run the test once
    with PLATE_JAX_RECORD_GOLDEN=1 and say why in the commit."""
    path = GOLDEN / f"{name}.json"
    if os.environ.get("PLATE_JAX_RECORD_GOLDEN"):
        path.write_text(json.dumps(results, indent=2) + "\n")
    expected = json.loads(path.read_text())
    actual = json.loads(json.dumps(results))  # tuples as lists, as in the file
    differences = list(_differences(actual, expected, name))
    assert not differences, f"{len(differences)} values differ from {path}: " + "; ".join(differences[:5])


def _differences(actual, expected, where: str):
    if isinstance(expected, dict) and isinstance(actual, dict):
        for key in expected.keys() | actual.keys():
            yield from _differences(actual.get(key), expected.get(key), f"{where}.{key}")
    elif isinstance(expected, list) and isinstance(actual, list):
        if len(actual) != len(expected):
            yield f"{where}: {len(actual)} entries, recorded {len(expected)}"
        for i, (a, e) in enumerate(zip(actual, expected, strict=False)):
            yield from _differences(a, e, f"{where}[{i}]")
    elif isinstance(expected, float) and isinstance(actual, int | float):
        if not math.isclose(actual, expected, rel_tol=1e-5, abs_tol=1e-12):
            yield f"{where}: {actual!r}, recorded {expected!r}"
    elif actual != expected:
        yield f"{where}: {actual!r}, recorded {expected!r}"
