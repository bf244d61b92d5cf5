"""Every test session sees 2 CPU devices, so multi-device code paths run on any machine, and compiles each program
once; shared fixtures."""

import atexit
import os
import shutil
import tempfile
from pathlib import Path

import jax
import pytest
from tiny import tiny_config

from plate_jax import training

jax.config.update("jax_platforms", "cpu")
jax.config.update("jax_num_cpu_devices", 2)

# The tests' many tiny runs build the same programs again (each run jits its own step): a persistent compilation cache
# in a fresh folder, which the processes the tests start inherit, compiles each program once per session.
COMPILATION_CACHE = tempfile.mkdtemp(prefix="plate-jax-tests-xla-")
atexit.register(shutil.rmtree, COMPILATION_CACHE, ignore_errors=True)
jax.config.update("jax_compilation_cache_dir", COMPILATION_CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
os.environ.update({
    "JAX_COMPILATION_CACHE_DIR": COMPILATION_CACHE,
    "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
    "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "-1",
})  # fmt: skip

# The real CrossTask annotations (crosstask_release/) and published splits (crosstask_splits/): $PLATE_JAX_CROSSTASK,
# else the folder `shared` beside the repository, where CI keeps them.
SHARED = Path(os.environ.get("PLATE_JAX_CROSSTASK") or Path(__file__).resolve().parents[1].parent / "shared")


@pytest.fixture(scope="session")
def shared() -> Path:
    """The folder SHARED names; tests that need it skip without it."""
    if not (SHARED / "crosstask_release" / "tasks_primary.txt").is_file():
        pytest.skip(f"needs the real CrossTask annotations at {SHARED / 'crosstask_release'}, which are absent")
    return SHARED


@pytest.fixture(scope="session")
def cache_dir(tmp_path_factory) -> Path:
    """Where the tiny worlds are generated, once per session."""
    return tmp_path_factory.mktemp("worlds")


@pytest.fixture(scope="session")
def tiny_run(cache_dir, tmp_path_factory) -> tuple[Path, dict]:
    """The reference run of the tiny config (one process, its 2 CPU devices): its workdir and train results.
    Tests read it and never write into it."""
    workdir = tmp_path_factory.mktemp("tiny_run")
    return workdir, training.train_and_evaluate(tiny_config(cache_dir), workdir)
