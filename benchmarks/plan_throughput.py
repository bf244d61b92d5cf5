"""Planning throughput: plans/s of jitted beam search, its share of the matmul roofline, and how it scales.

    python -m benchmarks.plan_throughput [--beam-sizes 1 2 5 10] [--horizons 3 4 8 16 32]
                                         [--batch-sizes 1 64 1024] [--repeats 3]

The paper's PlaTe (8 layers, 8 heads, width 128, 105 actions, 3200-d features) over the grid of beam sizes K, horizons
T and batch sizes; the recipe's (configs/crosstask_t3.py: whitening onto 128 directions, encoder 256, state 128, the
goal state in every token) over the same grid at T = 3 and 4; then the official code's architecture
(configs/reference_arch.py) at T = 3, batch 1 and 64. Random parameters and observations (speed does not depend on
their values). For each setting: the compile time, then `repeats` timed calls after one warm-up; plans/s from the
median, with the spread. Model FLOPs from plate_jax.flops; the roofline is a 4096^2 float32 matmul timed before every
setting. The scaling tables divide the time per plan at T = 32 by T = 4 (linear: 8) and at K = 10 by K = 1 (linear:
10). Writes benchmarks/results/plan_throughput.{json,md}.
"""

import argparse
from pathlib import Path

import jax
import jax.numpy as jnp

from benchmarks.common import (
    compile_timed,
    header,
    load_config,
    measured_run,
    time_calls,
    write_results,
)
from plate_jax.flops import plan_flops
from plate_jax.models import make_model
from plate_jax.planning import plan

CONFIGS = Path(__file__).parent.parent / "configs"
FEATURE_DIM = 3200


def measure(name, config, num_actions, beam_size, horizon, batch_size, repeats) -> dict:
    config = config.copy_and_resolve_references()
    config.data.horizon, config.model.plate.dropout = horizon, 0.0
    model = make_model(config, num_actions)
    obs = jax.random.normal(jax.random.key(0), (batch_size, 2, FEATURE_DIM))
    params = model.init(jax.random.key(1), jnp.zeros((1, horizon + 1, FEATURE_DIM)), jnp.zeros((1, horizon), jnp.int32))
    search = jax.jit(lambda params, start, goal: plan(model, params, start, goal, horizon=horizon, beam_size=beam_size))
    compiled, compile_seconds, _ = compile_timed(search, params, obs[:, 0], obs[:, 1])
    timing = time_calls(lambda: compiled(params, obs[:, 0], obs[:, 1]).actions.block_until_ready(), repeats,
                        compile_seconds)  # fmt: skip
    plans_per_second = batch_size / timing["median_seconds"]
    gflops = plan_flops(model, FEATURE_DIM, horizon, beam_size) * plans_per_second / 1e9
    return {
        "model": name,
        "beam_size": beam_size,
        "horizon": horizon,
        "batch_size": batch_size,
        **timing,
        "plans_per_second": plans_per_second,
        "model_gflops": gflops,
    }


def _ratio_table(runs, title, key, low, high, other) -> list[str]:
    """Time per plan at key=high over key=low, for each value of `other` (rows) and batch size (columns)."""
    batches = sorted({r["batch_size"] for r in runs})
    seconds = {(r[key], r[other], r["batch_size"]): r["median_seconds"] for r in runs}
    rows = sorted({r[other] for r in runs})
    lines = [f"### {title}", "", f"| {other} | " + " | ".join(f"batch {b}" for b in batches) + " |",
             "| --- |" + " --- |" * len(batches)]  # fmt: skip
    for row in rows:
        cells = [seconds.get((high, row, b), 0) / seconds[(low, row, b)] if (low, row, b) in seconds else None
                 for b in batches]  # fmt: skip
        lines.append(f"| {row} | " + " | ".join(f"{c:.1f}x" if c else "-" for c in cells) + " |")
    return [*lines, ""]


def _model_ratio_table(runs) -> list[str]:
    """Time per plan of the recipe's model over the paper's, at each (T, K) (rows) and batch size (columns)."""
    seconds = {(r["model"], r["horizon"], r["beam_size"], r["batch_size"]): r["median_seconds"] for r in runs}
    batches = sorted({b for m, _, _, b in seconds if m == "recipe"})
    head = "| T | K | " + " | ".join(f"batch {b}" for b in batches) + " |"
    lines = [
        "### Time per plan, the recipe's model over the paper's",
        "",
        head,
        "| --- | --- |" + " --- |" * len(batches),
    ]
    for t, k in sorted({(t, k) for m, t, k, _ in seconds if m == "recipe"}):
        cells = [seconds[("recipe", t, k, b)] / seconds[("paper", t, k, b)] for b in batches]
        lines.append(f"| {t} | {k} | " + " | ".join(f"{c:.2f}x" for c in cells) + " |")
    return [*lines, ""]


def to_markdown(result: dict) -> str:
    gflops = [r["gflops"] for r in result["rooflines"]]
    paper = [r for r in result["runs"] if r["model"] == "paper"]
    lines = [
        *header("Planning throughput", result),
        f"Matmul roofline (4096^2 float32, the best of {len(gflops)} timings in this run, before each setting and "
        f"after the last; they ranged {min(gflops):.0f}-{max(gflops):.0f}): {result['roofline_gflops']:.0f} GFLOP/s.",
        "",
        "| model | beam size K | T | batch | plans/s | s per call (median, min-max) | model GFLOP/s | of roofline | "
        "compile s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in result["runs"]:
        lines.append(
            f"| {r['model']} | {r['beam_size']} | {r['horizon']} | {r['batch_size']} | {r['plans_per_second']:,.1f} | "
            f"{r['median_seconds']:.4f} ({r['min_seconds']:.4f}-{r['max_seconds']:.4f}) | {r['model_gflops']:.1f} | "
            f"{100 * r['model_fraction']:.1f}% | {r['compile_seconds']:.1f} |"
        )
    lines.append("")
    lines += _ratio_table(paper, "Time per plan, T = 32 over T = 4 (linear in T: 8x)", "horizon", 4, 32, "beam_size")
    lines += _ratio_table(paper, "Time per plan, K = 10 over K = 1 (linear in K: 10x)", "beam_size", 1, 10, "horizon")
    lines += _model_ratio_table(result["runs"])
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--beam-sizes", type=int, nargs="+", default=[1, 2, 5, 10])
    parser.add_argument("--horizons", type=int, nargs="+", default=[3, 4, 8, 16, 32])
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 64, 1024])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    paper = load_config(CONFIGS / "crosstask_t3.py", "paper")
    recipe = load_config(CONFIGS / "crosstask_t3.py")
    reference = load_config(CONFIGS / "reference_arch.py")
    grid = [(k, t, b) for t in args.horizons for k in args.beam_sizes for b in args.batch_sizes]
    settings = [("paper", paper, 105, k, t, b) for k, t, b in grid]
    settings += [("recipe", recipe, 105, k, t, b) for k, t, b in grid if t in (3, 4)]
    settings += [("reference_arch", reference, 133, k, 3, b) for k in (1, 10) for b in (1, 64)]
    result = measured_run(measure, settings, args.repeats)
    write_results("plan_throughput", result, to_markdown(result))


if __name__ == "__main__":
    main()
