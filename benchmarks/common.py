"""What every benchmark shares: the machine it ran on, and writing results/<name>.{json,md}."""

import json
import multiprocessing
import platform
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).parent / "results"


def machine() -> str:
    return f"{platform.processor() or platform.machine()}, {multiprocessing.cpu_count()} cores"


def write_results(name: str, result: dict, markdown: str) -> None:
    """benchmarks/results/<name>.json and .md, and the markdown printed."""
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{name}.json").write_text(json.dumps(result, indent=2) + "\n")
    (RESULTS / f"{name}.md").write_text(markdown)
    print(markdown)


def time_calls(call, repeats: int) -> dict:
    """The first call's time (compilation included), then the median, min and max of `repeats` calls after one
    warm-up."""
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


def header(title: str, result: dict, note: str = "") -> list[str]:
    return [f"# {title}", "", f"Machine: {result['machine']}, {result['device']}. Median of {result['repeats']} calls "
            f"after a warm-up.{' ' + note if note else ''}", ""]  # fmt: skip
