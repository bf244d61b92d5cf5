"""Data parallelism on JAX's own runtime: jax.distributed for several processes, one mesh over all their devices.

Every process runs the same program. Parameters are replicated over a 1-D mesh (axis "data") of all devices of all
processes; each process feeds only its rows of every global batch, and XLA inserts the gradient all-reduce, so a step
computes what one device would compute on the whole global batch.
"""

from __future__ import annotations

import os

import jax
import ml_collections
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from plate_jax.data.pipeline import Batch

# Task counts of the schedulers whose jobs jax.distributed.initialize() configures by itself.
_SCHEDULER_TASKS = ("SLURM_NTASKS", "OMPI_COMM_WORLD_SIZE")


def initialize(config: ml_collections.ConfigDict) -> None:
    """Join the process group when a coordinator is configured; a no-op for one process.

    The coordinator comes from config.distributed (coordinator_address, num_processes, process_id), or from the
    environment: JAX_COORDINATOR_ADDRESS with JAX_NUM_PROCESSES and JAX_PROCESS_ID, or a scheduler JAX detects
    itself (SLURM, Open MPI). Must run before any other JAX call.
    """
    d = config.distributed
    address = d.coordinator_address or os.environ.get("JAX_COORDINATOR_ADDRESS", "")
    if address:
        num_processes = d.num_processes or _env_int("JAX_NUM_PROCESSES")
        process_id = d.process_id if d.process_id >= 0 else _env_int("JAX_PROCESS_ID")
        jax.distributed.initialize(address, num_processes, process_id)
    elif any(int(os.environ.get(name, 1)) > 1 for name in _SCHEDULER_TASKS):
        jax.distributed.initialize()


def _env_int(name: str) -> int | None:
    value = os.environ.get(name)
    return None if value is None else int(value)


def data_mesh(num_devices: int = 0) -> Mesh:
    """A 1-D mesh ("data") over all devices of all processes, or the first `num_devices` of one process."""
    devices = jax.devices()
    if num_devices:
        if jax.process_count() > 1 and num_devices != len(devices):
            raise ValueError(
                f"train.num_devices={num_devices}: with {jax.process_count()} processes training uses all "
                f"{len(devices)} devices (set 0)"
            )
        if num_devices > len(devices):
            raise ValueError(f"train.num_devices={num_devices} exceeds the {len(devices)} devices here")
        devices = devices[:num_devices]
    return Mesh(np.array(devices), ("data",))


def replicate(mesh: Mesh, tree):
    """Every leaf as a global array replicated over the mesh (the same host value on every process)."""
    sharding = NamedSharding(mesh, PartitionSpec())

    def put(x):
        x = np.asarray(jax.device_get(x))
        return jax.make_array_from_callback(x.shape, sharding, lambda index: x[index])

    return jax.tree.map(put, tree)


def global_batch(mesh: Mesh, local_batch: Batch, *, seed_axis: bool = False) -> Batch:
    """The global batch, sharded over the mesh's "data" axis, from this process's rows of it (pipeline.batches with
    process_index / process_count). With `seed_axis`, arrays are [S, B, ...] and the rows are their second axis."""
    sharding = NamedSharding(mesh, PartitionSpec(None, "data") if seed_axis else PartitionSpec("data"))
    return {key: jax.make_array_from_process_local_data(sharding, value) for key, value in local_batch.items()}


def to_host(tree):
    """Host (numpy) copies of replicated global arrays: what every process can read, evaluate and log."""
    return jax.tree.map(lambda x: np.asarray(x.addressable_data(0)) if isinstance(x, jax.Array) else x, tree)


def sharded_map(fn, replicated, batched, *, batch_size: int, devices=None):
    """fn(replicated, batch) over the rows of `batched` (a tree of arrays with leading axis N), in batches of one
    compiled shape: min(batch_size, N) rounded up to a multiple of the device count, the last batch padded by
    repeating its last row. Batches are sharded over `devices` (default: this process's), `replicated` is on every
    one of them. Returns fn's outputs (a tree of arrays with leading axis the batch) as numpy, padding dropped."""
    mesh = Mesh(np.array(jax.local_devices() if devices is None else devices), ("data",))
    replicated = jax.device_put(replicated, NamedSharding(mesh, PartitionSpec()))
    rows = NamedSharding(mesh, PartitionSpec("data"))
    n = len(jax.tree.leaves(batched)[0])
    size = -(-min(batch_size, n) // mesh.size) * mesh.size
    outputs = []
    for start in range(0, n, size):
        count = min(size, n - start)

        def pad(x, start=start, count=count):
            part = x[start : start + count]
            return np.concatenate([part, np.repeat(part[-1:], size - count, 0)])

        out = fn(replicated, jax.device_put(jax.tree.map(pad, batched), rows))
        outputs.append(jax.tree.map(lambda y, count=count: np.asarray(y)[:count], out))
    return jax.tree.map(lambda *parts: np.concatenate(parts), *outputs)
