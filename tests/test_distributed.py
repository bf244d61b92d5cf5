"""Data parallelism: 2 processes on localhost (JAX's distributed runtime, gloo CPU collectives) train like 1 process,
checkpoints move between device and process counts, and sharded planning returns the plans of one device."""

import os
import socket
import subprocess
import sys
from pathlib import Path

import chex
import jax
import numpy as np
import pytest
from tiny import TINY, final_params, tiny_config

from plate_jax import distributed, planning, training
from plate_jax.data import load_datasets
from plate_jax.models import make_model

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT_S = 900  # a guard against a hang, not a time limit: on 2 loaded cores one run took over 240 s


@pytest.fixture(scope="module")
def one_process(tiny_run):
    """The reference: one process, its 2 CPU devices (tests/conftest.py)."""
    return tiny_run[0]


def assert_trees_close(a, b):
    chex.assert_trees_all_close(a, b, rtol=1e-4, atol=1e-6)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def train_two_processes(workdir, cache_dir, **overrides):
    """train.py in 2 processes of 1 CPU device each, joined through the standard environment variables."""
    flags = {**TINY, "data.cache_dir": cache_dir, **overrides}
    command = [sys.executable, "train.py", "--config", "configs/synthetic_t3.py:plain", "--workdir", str(workdir)]
    command += [f"--config.{key}={value}" for key, value in flags.items()]
    address = f"127.0.0.1:{free_port()}"
    logs = [Path(workdir).with_name(f"{Path(workdir).name}.process{rank}.log") for rank in range(2)]
    processes = []
    try:
        for rank, log in enumerate(logs):
            env = {
                # not the session's compilation cache (tests/conftest.py): with it a two-process run hung (jax 0.12.1)
                **{k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"},
                "JAX_PLATFORMS": "cpu",
                "JAX_NUM_CPU_DEVICES": "1",
                "JAX_COORDINATOR_ADDRESS": address,
                "JAX_NUM_PROCESSES": "2",
                "JAX_PROCESS_ID": str(rank),
            }
            with log.open("w") as out:  # files, not pipes: a full pipe would stall one process and so both
                processes.append(subprocess.Popen(command, cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT))
        for process in processes:
            process.wait(timeout=TIMEOUT_S)
    finally:
        for process in processes:  # on a timeout or an error, nothing is left running
            if process.poll() is None:
                process.kill()
                process.wait()
    outputs = [log.read_text() for log in logs]
    for rank, (process, output) in enumerate(zip(processes, outputs, strict=True)):
        assert process.returncode == 0, f"process {rank}:\n{output[-3000:]}"
    return outputs


@pytest.mark.parametrize(
    "fields, env, expected",
    [
        ({}, {}, None),  # one process: nothing to join
        ({}, {"SLURM_NTASKS": "1"}, None),  # a one-task job is one process too
        ({}, {"SLURM_NTASKS": "4"}, ()),  # JAX reads the rest from SLURM
        ({}, {"JAX_COORDINATOR_ADDRESS": "h:1", "JAX_NUM_PROCESSES": "2", "JAX_PROCESS_ID": "1"}, ("h:1", 2, 1)),
        (
            {"coordinator_address": "c:2", "num_processes": 3, "process_id": 0},
            {"JAX_COORDINATOR_ADDRESS": "h:1", "JAX_NUM_PROCESSES": "2", "JAX_PROCESS_ID": "1"},
            ("c:2", 3, 0),  # config fields win over the environment
        ),
    ],
)
def test_initialize_joins_what_the_config_or_environment_names(fields, env, expected, monkeypatch, tmp_path):
    jax_variables = ("JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID")
    for name in (*jax_variables, "SLURM_NTASKS", "OMPI_COMM_WORLD_SIZE"):
        monkeypatch.delenv(name, raising=False)
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    calls = []
    monkeypatch.setattr(jax.distributed, "initialize", lambda *args: calls.append(args))
    distributed.initialize(tiny_config(tmp_path, **{f"distributed.{k}": v for k, v in fields.items()}))
    assert calls == ([] if expected is None else [expected])


def test_two_processes_train_like_one_process(one_process, cache_dir, tmp_path):
    outputs = train_two_processes(tmp_path, cache_dir)
    assert "greedy planning, best checkpoint" in outputs[0] and "greedy planning" not in outputs[1]  # process 0 reports
    assert_trees_close(final_params(tmp_path), final_params(one_process))
    lines = (tmp_path / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == len((one_process / "metrics.jsonl").read_text().splitlines())  # one writer, no duplicates


def test_a_one_device_checkpoint_resumes_in_two_processes(one_process, cache_dir, tmp_path):
    training.train_and_evaluate(tiny_config(cache_dir, **{"train.num_epochs": 2, "train.num_devices": 1}), tmp_path)
    outputs = train_two_processes(tmp_path, cache_dir)  # 2 more epochs, restored by both processes
    assert "resumed from step" in outputs[0]
    assert_trees_close(final_params(tmp_path), final_params(one_process))


def test_results_do_not_depend_on_the_device_count(one_process, cache_dir, tmp_path):
    training.train_and_evaluate(tiny_config(cache_dir, **{"train.num_devices": 1}), tmp_path)
    assert_trees_close(final_params(tmp_path), final_params(one_process))


def test_sharded_planning_returns_the_plans_of_one_device(one_process, cache_dir):
    config = tiny_config(cache_dir)
    test = load_datasets(config.data).test
    model = make_model(config, test.num_actions)
    variables = {"params": final_params(one_process)}
    options = {"batch_size": 7, "beam_size": 3}  # 7 rows: every batch is padded to split over 2 devices
    two = planning.plan_set(model, variables, test, **options)
    one = planning.plan_set(model, variables, test, devices=jax.local_devices()[:1], **options)
    assert jax.local_device_count() == 2 and len(test) % 7
    np.testing.assert_array_equal(two, one)


def test_sharded_map_pads_each_batch_to_one_shape_and_drops_the_padding():
    seen = []

    def double(scale, batch):
        seen.append((batch["x"].shape, len(batch["x"].sharding.device_set)))
        return {"y": batch["x"] * scale, "first": batch["x"][:, 0]}

    x = np.arange(14.0).reshape(7, 2)
    out = distributed.sharded_map(double, 2.0, {"x": x}, batch_size=3)
    np.testing.assert_array_equal(out["y"], 2 * x)
    np.testing.assert_array_equal(out["first"], x[:, 0])
    assert seen == [((4, 2), 2)] * 2  # 3 rows rounded up to split over 2 devices; 7 rows in two batches
