"""Every test session sees 2 CPU devices, so multi-device code paths run on any machine."""

from pathlib import Path

import jax
import pytest

jax.config.update("jax_platforms", "cpu")
jax.config.update("jax_num_cpu_devices", 2)

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


@pytest.fixture(scope="session")
def shared() -> Path:
    """../shared (the real CrossTask annotations and published splits); tests that need it skip without it."""
    if not (SHARED / "crosstask_release" / "tasks_primary.txt").is_file():
        pytest.skip(f"needs the real CrossTask annotations at {SHARED / 'crosstask_release'}, which are absent")
    return SHARED
