"""Planning throughput of the paper-size PlaTe (8 layers, 8 heads, d_model 128, 105 actions, 3200-d features).

    python -m benchmarks.plan_throughput [--beam-sizes 1 10] [--horizons 3 4] [--batch-sizes 1024] [--repeats 5]

Random parameters and observations (speed does not depend on their values). For each setting: the first call's
compile time, then `repeats` timed calls after one warm-up; plans/s from the median, with the spread. Writes
benchmarks/results/plan_throughput.{json,md}.
"""

import argparse

import jax
import jax.numpy as jnp

from benchmarks.common import header, machine, time_calls, write_results
from plate_jax.model import PlanningTransformer
from plate_jax.planning import plan

FEATURE_DIM, NUM_ACTIONS = 3200, 105


def measure(beam_size: int, horizon: int, batch_size: int, repeats: int) -> dict:
    model = PlanningTransformer(num_actions=NUM_ACTIONS, max_len=horizon, dropout=0.0)
    obs = jax.random.normal(jax.random.key(0), (batch_size, 2, FEATURE_DIM))
    params = model.init(jax.random.key(1), jnp.zeros((1, horizon + 1, FEATURE_DIM)), jnp.zeros((1, horizon), jnp.int32))

    def call():
        result = plan(model, params, obs[:, 0], obs[:, 1], horizon=horizon, beam_size=beam_size)
        return result.actions.block_until_ready()

    timing = time_calls(call, repeats)
    return {
        "beam_size": beam_size,
        "horizon": horizon,
        "batch_size": batch_size,
        **timing,
        "plans_per_second": batch_size / timing["median_seconds"],
    }


def to_markdown(result: dict) -> str:
    note = "The official PyTorch code plans 6.0 plans/s (T = 3) and 3.9 (T = 4) on our 2-core CPU."
    lines = [
        *header("Planning throughput, paper-size PlaTe", result, note),
        "| beam size K | T | batch | plans/s | seconds per call (median, min-max) | compile s |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in result["runs"]:
        lines.append(
            f"| {r['beam_size']} | {r['horizon']} | {r['batch_size']} | {r['plans_per_second']:,.0f} | "
            f"{r['median_seconds']:.3f} ({r['min_seconds']:.3f}-{r['max_seconds']:.3f}) | {r['compile_seconds']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--beam-sizes", type=int, nargs="+", default=[1, 10])
    parser.add_argument("--horizons", type=int, nargs="+", default=[3, 4])
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1024])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    runs = [measure(k, t, b, args.repeats) for t in args.horizons for k in args.beam_sizes for b in args.batch_sizes]
    result = {
        "machine": machine(),
        "device": str(jax.devices()[0].device_kind),
        "repeats": args.repeats,
        "runs": runs,
    }
    write_results("plan_throughput", result, to_markdown(result))


if __name__ == "__main__":
    main()
