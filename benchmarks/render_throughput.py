"""Frames/s of the pure-JAX reaching renderer on this machine (vmapped batches, jitted).

    python -m benchmarks.render_throughput [--sizes 64 128] [--batch-sizes 1 64] [--repeats 5]

Random fingertip and block positions and training appearances. Compile time apart, one warm-up, then the median of
`repeats` calls. Writes benchmarks/results/render_throughput.{json,md}.
"""

import argparse

import jax

from benchmarks.common import header, machine, time_calls, write_results
from plate_jax.envs import reacher, render


def measure(size: int, batch_size: int, repeats: int) -> dict:
    keys = jax.random.split(jax.random.key(0), batch_size)
    tips = jax.vmap(lambda k: reacher.sample_position(reacher.ReacherConfig(), k))(keys)
    appearances = jax.vmap(lambda k: render.sample_appearance(k))(keys)
    draw = jax.jit(jax.vmap(lambda t, a, k: render.render(t, t, a, k, size)))

    def call():
        return draw(tips, appearances, keys).block_until_ready()

    timing = time_calls(call, repeats)
    return {
        "size": size,
        "batch_size": batch_size,
        **timing,
        "frames_per_second": batch_size / timing["median_seconds"],
    }


def to_markdown(result: dict) -> str:
    lines = [
        *header("Renderer throughput", result),
        "| image size | batch | frames/s | compile s |",
        "| --- | --- | --- | --- |",
    ]
    for r in result["runs"]:
        lines.append(
            f"| {r['size']} | {r['batch_size']} | {r['frames_per_second']:,.0f} | {r['compile_seconds']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 64])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    runs = [measure(s, b, args.repeats) for s in args.sizes for b in args.batch_sizes]
    result = {"machine": machine(), "device": str(jax.devices()[0].device_kind), "repeats": args.repeats, "runs": runs}
    write_results("render_throughput", result, to_markdown(result))


if __name__ == "__main__":
    main()
