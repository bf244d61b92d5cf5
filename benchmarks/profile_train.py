"""Where a training step's time goes: a jax.profiler trace of the jitted train step, summarised.

    python -m benchmarks.profile_train [--config configs/crosstask_t3.py] [--batch-size 256] [--steps 5]
                                       [--trace-dir /tmp/plate_jax_trace]

The step and its random batch are benchmarks.train_throughput's. After two warm-up steps, `steps` steps are traced;
the XLA operations in the trace are split into matrix products (dot and convolution thunks, fused or not) and the
rest. Per step: the wall time, the time while at least one product runs and the model GFLOP/s within it (what the
products reach), the time while only other operations run (what the products wait for), and the costliest other
operations by the JAX operation they come from. The trace stays in --trace-dir for TensorBoard or Perfetto.
Writes benchmarks/results/profile_train_<config>_b<batch>.{json,md}.
"""

import argparse
import collections
import gzip
import json
import re
from pathlib import Path

import jax

from benchmarks.common import load_config, machine, write_results
from benchmarks.train_throughput import FEATURE_DIM, train_setup
from plate_jax.flops import sample_flops

PRODUCT = re.compile(r"= \S+ (dot|convolution)\(")


def hlo_index(hlo: str) -> tuple[set[str], dict[str, str]]:
    """The instructions of a compiled module that are (or fuse) a matrix product, and each one's JAX op_name."""
    products, product_computations, computation, calls, op_names = set(), set(), None, {}, {}
    for line in hlo.splitlines():
        if line and not line.startswith(" ") and line.rstrip().endswith("{"):
            computation = line.split(" ")[0].lstrip("%")
        match = re.match(r"\s*(?:ROOT )?%?([\w.\-]+) = ", line)
        if not match:
            continue
        name = match.group(1)
        if PRODUCT.search(line):
            products.add(name)
            product_computations.add(computation)
        called = re.search(r"calls=%?([\w.\-]+)", line)
        if called:
            calls[name] = called.group(1)
        op_name = re.search(r'op_name="([^"]+)"', line)
        op_names[name] = op_name.group(1) if op_name else ""
    products |= {name for name, called in calls.items() if called in product_computations}
    return products, op_names


def busy_time(intervals: list[tuple[float, float]]) -> float:
    """Length of the union of [start, end) intervals."""
    total, current = 0.0, None
    for start, end in sorted(intervals):
        if current is None or start > current[1]:
            total += 0 if current is None else current[1] - current[0]
            current = [start, end]
        else:
            current[1] = max(current[1], end)
    return total + (0 if current is None else current[1] - current[0])


def summarise(events: list[dict], products: set[str], op_names: dict[str, str], steps: int, flops: float) -> dict:
    ops = [e for e in events if e.get("ph") == "X" and e.get("args", {}).get("hlo_op") in op_names]
    interval = lambda e: (e["ts"], e["ts"] + e["dur"])  # noqa: E731  (microseconds)
    is_product = [e["args"]["hlo_op"] in products for e in ops]
    wall = max(e["ts"] + e["dur"] for e in ops) - min(e["ts"] for e in ops)
    product_time = busy_time([interval(e) for e, p in zip(ops, is_product, strict=False) if p])
    other = collections.Counter()
    for e, p in zip(ops, is_product, strict=False):
        if not p:
            source = re.sub(r"\d+", "N", op_names[e["args"]["hlo_op"]].split("/", 1)[-1]) or e["args"]["hlo_op"]
            other[source] += e["dur"]
    per_step = lambda microseconds: microseconds / steps / 1e3  # noqa: E731  (milliseconds per step)
    return {
        "wall_ms": per_step(wall),
        "product_busy_ms": per_step(product_time),
        "product_gflops": flops / (product_time / steps / 1e6) / 1e9,
        "other_only_ms": per_step(wall - product_time),
        "costliest_other_ops_ms": {k: per_step(v) for k, v in other.most_common(12)},
    }


def to_markdown(r: dict) -> str:
    lines = [
        f"# Profile of the train step: {r['config']}, batch {r['batch_size']}",
        "",
        f"Machine: {r['machine']}, {r['device']}. {r['steps']} traced steps after two warm-up steps; trace in "
        f"{r['trace_dir']}.",
        "",
        f"- wall time per step: {r['wall_ms']:.1f} ms ({r['model_gflops']:.0f} model GFLOP/s)",
        f"- some matrix product running: {r['product_busy_ms']:.1f} ms, at {r['product_gflops']:.0f} model GFLOP/s",
        f"- only other operations running (or none): {r['other_only_ms']:.1f} ms",
        "",
        "| other operations, by JAX source (all threads) | ms per step |",
        "| --- | --- |",
        *[f"| `{name[-90:]}` | {ms:.2f} |" for name, ms in r["costliest_other_ops_ms"].items()],
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default="configs/crosstask_t3.py")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--trace-dir", default="/tmp/plate_jax_trace")
    args = parser.parse_args()
    config = load_config(args.config)
    model, state, batch, step = train_setup(config, args.batch_size)
    hlo = step.lower(state, batch).compile().as_text()
    for _ in range(2):
        state, sums = step(state, batch)
    jax.block_until_ready(sums)
    with jax.profiler.trace(args.trace_dir):
        for _ in range(args.steps):
            state, sums = step(state, batch)
        jax.block_until_ready(sums)
    trace = max(Path(args.trace_dir).glob("**/*.trace.json.gz"), key=lambda p: p.stat().st_mtime)
    events = json.loads(gzip.decompress(trace.read_bytes()))["traceEvents"]
    flops = sample_flops(model, FEATURE_DIM, config.data.horizon).train * args.batch_size
    summary = summarise(events, *hlo_index(hlo), args.steps, flops)
    name = Path(args.config).stem
    result = {
        "machine": machine(),
        "device": str(jax.devices()[0].device_kind),
        "config": name,
        "batch_size": args.batch_size,
        "steps": args.steps,
        "trace_dir": args.trace_dir,
        "model_gflops": flops / (summary["wall_ms"] / 1e3) / 1e9,
        **summary,
    }
    write_results(f"profile_train_{name}_b{args.batch_size}", result, to_markdown(result))


if __name__ == "__main__":
    main()
