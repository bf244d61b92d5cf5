"""What every benchmark shares: the machine it ran on, and writing results/<name>.{json,md}."""

import json
import multiprocessing
import platform
from pathlib import Path

RESULTS = Path(__file__).parent / "results"


def machine() -> str:
    return f"{platform.processor() or platform.machine()}, {multiprocessing.cpu_count()} cores"


def write_results(name: str, result: dict, markdown: str) -> None:
    """benchmarks/results/<name>.json and .md, and the markdown printed."""
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{name}.json").write_text(json.dumps(result, indent=2) + "\n")
    (RESULTS / f"{name}.md").write_text(markdown)
    print(markdown)
