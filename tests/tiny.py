"""A tiny synthetic-world config that trains in seconds, for the training and evaluation tests."""

from pathlib import Path

from plate_jax.checkpointing import Checkpoints
from plate_jax.config import base_config

TINY = {
    "data.source": "synthetic",
    "data.world.num_tasks": 3,
    "data.world.num_actions": 10,
    "data.world.videos_per_task": 12,
    "data.features.feature_dim": 16,
    "model.d_model": 16,
    "model.num_layers": 2,
    "model.num_heads": 2,
    "model.mlp_dim": 32,
    "train.batch_size": 8,
    "train.num_epochs": 4,
    "train.eval_every": 2,
    "train.log_every": 3,
    "train.learning_rate": 1e-3,
}


def tiny_config(cache_dir, **overrides):
    config = base_config()
    for key, value in {**TINY, "data.cache_dir": str(cache_dir), **overrides}.items():
        *path, leaf = key.split(".")
        node = config
        for name in path:
            node = node[name]
        node[leaf] = value
    config.lock()
    return config


def final_params(workdir):
    checkpoints = Checkpoints(Path(workdir) / "checkpoints")
    params = checkpoints.read("latest")["params"]
    checkpoints.close()
    return params
