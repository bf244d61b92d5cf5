"""What every benchmark shares: the machine, a matmul roofline, timing, memory, and writing results/<name>.{json,md}."""

import importlib.util
import json
import multiprocessing
import platform
import resource
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

RESULTS = Path(__file__).parent / "results"


def machine() -> str:
    return f"{platform.processor() or platform.machine()}, {multiprocessing.cpu_count()} cores"


def load_config(path: str | Path, variant: str = ""):
    """get_config(variant) of a configs/*.py file (its default without one)."""
    spec = importlib.util.spec_from_file_location(Path(path).stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.get_config(variant) if variant else module.get_config()


def write_results(name: str, result: dict, markdown: str) -> None:
    """benchmarks/results/<name>.json and .md, and the markdown printed."""
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{name}.json").write_text(json.dumps(result, indent=2) + "\n")
    (RESULTS / f"{name}.md").write_text(markdown)
    print(markdown)


def time_calls(call, repeats: int, compile_seconds: float | None = None) -> dict:
    """The median, min and max of `repeats` calls after one warm-up. Without `compile_seconds` (an ahead-of-time
    compile measured by the caller), the first call's time is reported as the compile time."""
    if compile_seconds is None:
        start = time.perf_counter()
        call()
        compile_seconds = time.perf_counter() - start
    call()
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        seconds.append(time.perf_counter() - start)
    return {"compile_seconds": compile_seconds, "median_seconds": float(np.median(seconds)),
            "min_seconds": min(seconds), "max_seconds": max(seconds)}  # fmt: skip


def compile_timed(jitted, *args) -> tuple[object, float, int]:
    """jitted.lower(*args).compile(): the executable, the compile seconds, and the bytes XLA plans for one call
    (arguments, outputs and temporaries, less donated aliases)."""
    start = time.perf_counter()
    compiled = jitted.lower(*args).compile()
    seconds = time.perf_counter() - start
    memory = compiled.memory_analysis()
    planned = memory.argument_size_in_bytes + memory.output_size_in_bytes + memory.temp_size_in_bytes
    return compiled, seconds, planned - memory.alias_size_in_bytes


def matmul_roofline(size: int = 4096, repeats: int = 5) -> dict:
    """GFLOP/s of a jitted [size, size] x [size, size] float32 matmul: the machine's practical peak for this backend."""
    a = jax.random.normal(jax.random.key(0), (size, size), jnp.float32)
    b = jax.random.normal(jax.random.key(1), (size, size), jnp.float32)
    matmul = jax.jit(jnp.matmul)
    timing = time_calls(lambda: matmul(a, b).block_until_ready(), repeats)
    return {"size": size, **timing, "gflops": 2 * size**3 / timing["median_seconds"] / 1e9}


def gemm_gflops(m: int, k: int, n: int, repeats: int = 5) -> float:
    """GFLOP/s of one jitted [m, k] x [k, n] float32 matmul alone: what the backend reaches at a model's own shapes."""
    a = jax.random.normal(jax.random.key(0), (m, k), jnp.float32)
    b = jax.random.normal(jax.random.key(1), (k, n), jnp.float32)
    matmul = jax.jit(jnp.matmul)
    timing = time_calls(lambda: matmul(a, b).block_until_ready(), repeats)
    return 2 * m * k * n / timing["median_seconds"] / 1e9


def peak_rss_mib() -> float:
    """This process's peak resident memory so far."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def header(title: str, result: dict, note: str = "") -> list[str]:
    return [f"# {title}", "", f"Machine: {result['machine']}, {result['device']}. Median of {result['repeats']} calls "
            f"after a warm-up.{' ' + note if note else ''}", ""]  # fmt: skip


def measured_run(measure, settings: list[tuple], repeats: int) -> dict:
    """measure(*setting, repeats) for each setting, with the matmul roofline timed before each setting and after the
    last, and every `*_gflops` figure also as `*_fraction` of the best of those rooflines: this machine's speed drifts,
    and a roofline timed in a slow minute would flatter every fraction."""
    rooflines, runs = [], []
    for setting in settings:
        rooflines.append(matmul_roofline(repeats=3))
        runs.append(measure(*setting, repeats))
    rooflines.append(matmul_roofline(repeats=3))
    peak = max(r["gflops"] for r in rooflines)
    for run in runs:
        for key in [k for k in run if k.endswith("_gflops")]:
            run[key.removesuffix("_gflops") + "_fraction"] = run[key] / peak
    return {
        "machine": machine(),
        "device": str(jax.devices()[0].device_kind),
        "repeats": repeats,
        "rooflines": rooflines,
        "roofline_gflops": peak,
        "peak_rss_mib": peak_rss_mib(),
        "runs": runs,
    }
