"""Training throughput: samples/s of the jitted train step, and its share of the machine's matmul roofline.

    python -m benchmarks.train_throughput [--batch-sizes 64 256 1024] [--reference-batch-sizes 90 256 1024]
                                          [--repeats 5]

Two models on 3200-d feature windows: the paper's (configs/crosstask_t3.py and _t4.py: 8 layers, 8 heads, width
128, 105 actions) at T = 3 and 4, and the official code's architecture (configs/reference_arch.py, T = 3). Random
observations and actions (speed does not depend on their values); the step is training's own (train_step under
jax.jit, the state donated), dropout on. For each setting: the compile time, then `repeats` timed steps after one
warm-up; samples/s from the median, with the spread. Model FLOPs are counted by plate_jax.flops; the roofline is a
4096^2 float32 matmul timed before every setting, and "GEMM at model shape" is the MLP's [B*T, D] x [D, M] product
timed alone, the ceiling the backend's matmul reaches at this model's sizes. Writes
benchmarks/results/train_throughput.{json,md}.
"""

import argparse
from pathlib import Path

import jax
import numpy as np

from benchmarks.common import (
    compile_timed,
    gemm_gflops,
    header,
    load_config,
    measured_run,
    time_calls,
    write_results,
)
from plate_jax.flops import sample_flops
from plate_jax.models import make_model
from plate_jax.models.plate import count_params
from plate_jax.steps import create_train_state, train_step

CONFIGS = Path(__file__).parent.parent / "configs"
FEATURE_DIM = 3200
NUM_ACTIONS = {"merged": 105, "task_specific": 133}


def train_setup(config, batch_size: int):
    """The model, a fresh train state, a random batch on the device, and the jitted train step (state donated)."""
    horizon = config.data.horizon
    model = make_model(config, NUM_ACTIONS[config.data.vocabulary])
    state = create_train_state(config, model, (FEATURE_DIM,), np.float32, jax.random.key(0))
    rng = np.random.default_rng(0)
    batch = {
        "obs": rng.standard_normal((batch_size, horizon + 1, FEATURE_DIM), np.float32),
        "actions": rng.integers(0, model.num_actions, (batch_size, horizon), dtype=np.int32),
    }
    step = jax.jit(lambda state, batch: train_step(state, batch, jax.random.key(1)), donate_argnums=0)
    return model, state, jax.device_put(batch), step


def measure(name: str, config, batch_size: int, repeats: int) -> dict:
    horizon = config.data.horizon
    model, state, batch, step = train_setup(config, batch_size)
    step, compile_seconds, planned_bytes = compile_timed(step, state, batch)
    box = [state]

    def call():
        box[0], sums = step(box[0], batch)
        jax.block_until_ready(sums)

    timing = time_calls(call, repeats, compile_seconds)
    samples_per_second = batch_size / timing["median_seconds"]
    gflops = sample_flops(model, FEATURE_DIM, horizon).train * samples_per_second / 1e9
    gemm = gemm_gflops(batch_size * horizon, model.d_model, model.mlp_dim)
    return {
        "model": name,
        "horizon": horizon,
        "batch_size": batch_size,
        "params": count_params(state.params),
        "train_flops_per_sample": sample_flops(model, FEATURE_DIM, horizon).train,
        **timing,
        "samples_per_second": samples_per_second,
        "model_gflops": gflops,
        "gemm_at_model_shape_gflops": gemm,
        "xla_planned_mib": planned_bytes / 2**20,
    }


def to_markdown(result: dict) -> str:
    gflops = [r["gflops"] for r in result["rooflines"]]
    lines = [
        *header("Training throughput", result),
        f"Matmul roofline (4096^2 float32, the best of {len(gflops)} timings in this run, before each setting and "
        f"after the last; they ranged {min(gflops):.0f}-{max(gflops):.0f}): {result['roofline_gflops']:.0f} GFLOP/s. "
        f"Peak RSS of the run: {result['peak_rss_mib']:,.0f} MiB.",
        "",
        "| model | T | batch | samples/s | s per step (median, min-max) | model GFLOP/s | of roofline | "
        "GEMM at model shape, of roofline | compile s | XLA memory MiB |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in result["runs"]:
        lines.append(
            f"| {r['model']} ({r['params'] / 1e6:.1f} M) | {r['horizon']} | {r['batch_size']} | "
            f"{r['samples_per_second']:,.1f} | {r['median_seconds']:.3f} "
            f"({r['min_seconds']:.3f}-{r['max_seconds']:.3f}) | {r['model_gflops']:.0f} | "
            f"{100 * r['model_fraction']:.0f}% | {100 * r['gemm_at_model_shape_fraction']:.0f}% | "
            f"{r['compile_seconds']:.1f} | {r['xla_planned_mib']:,.0f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[64, 256, 1024])
    parser.add_argument("--reference-batch-sizes", type=int, nargs="+", default=[90, 256, 1024])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    paper = {t: load_config(CONFIGS / f"crosstask_t{t}.py", "paper") for t in (3, 4)}
    settings = [("paper", paper[t], b) for t in (3, 4) for b in args.batch_sizes]
    reference = load_config(CONFIGS / "reference_arch.py")
    settings += [("reference_arch", reference, b) for b in args.reference_batch_sizes]
    result = measured_run(measure, settings, args.repeats)
    write_results("train_throughput", result, to_markdown(result))


if __name__ == "__main__":
    main()
