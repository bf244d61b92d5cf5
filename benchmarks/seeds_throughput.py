"""Seeds as an axis: the cost of training S seeds in one vmapped step (train.num_seeds), against one seed.

    python -m benchmarks.seeds_throughput [--seeds 1 2 5] [--rounds 3] [--repeats 10] [--epochs 10] [--image-rounds 2]

Three measurements:
- the jitted train step alone (train_step vmapped over the seed axis, the state donated) of configs/synthetic_t3.py's
  model and optimiser on random 3200-d windows, batch 64 per seed, T = 3: seconds per step for each S, and for the
  largest S in chunks of one seed (train.seed_chunk = 1: one after another inside the step), in interleaved rounds
  (so the VM's drift hits every S alike), with each round's ratio to S = 1;
- the same for configs/ur5_t3.py's image model on random 128x128 RGB windows, for S = 1 and the largest S, vmapped
  (each convolution becomes a grouped one over the seeds) and in chunks of one;
- whole training runs on the built-in world (train_and_evaluate for `epochs` epochs, validation and checkpoints
  included, into a temporary workdir), for S = 1 and the largest S: wall time and its ratio.
Writes benchmarks/results/seeds_throughput.{json,md}.
"""

import argparse
import functools
import tempfile
import time

import jax
import numpy as np

from benchmarks.common import header, load_config, machine, time_calls, write_results
from benchmarks.train_throughput import CONFIGS, FEATURE_DIM
from plate_jax.envs import reacher
from plate_jax.models import make_model
from plate_jax.steps import create_train_states, seed_keys, seeds_step
from plate_jax.training import train_and_evaluate

BATCH = 64
IMAGE = (128, 128, 3)  # the UR5 benchmark's frames


def step_seconds(num_seeds: int, repeats: int, image: bool = False, chunk: int = 0) -> float:
    """Seconds per train step of S seeds, vmapped in chunks of `chunk` (0: all at once): configs/synthetic_t3.py's
    model on 3200-d windows, or with `image` configs/ur5_t3.py's on 128x128 RGB windows."""
    config = load_config(CONFIGS / ("ur5_t3.py" if image else "synthetic_t3.py"))
    config.train.update(num_seeds=num_seeds, seed_chunk=chunk)
    obs_shape, obs_dtype = (IMAGE, np.uint8) if image else ((FEATURE_DIM,), np.float32)
    model = make_model(config, len(reacher.ACTIONS) if image else config.data.world.num_actions)
    states = create_train_states(config, model, obs_shape, obs_dtype, total_steps=10_000)
    _, keys = seed_keys(config)
    rng = np.random.default_rng(0)
    shape = (*((num_seeds,) if num_seeds > 1 else ()), BATCH)
    obs = (
        rng.integers(0, 256, (*shape, 4, *IMAGE), np.uint8)
        if image
        else rng.standard_normal((*shape, 4, FEATURE_DIM), np.float32)
    )
    batch = jax.device_put({"obs": obs, "actions": rng.integers(0, model.num_actions, (*shape, 3), dtype=np.int32)})
    step = jax.jit(functools.partial(seeds_step, chunk=chunk), donate_argnums=0)
    box = [states]

    def call():
        box[0], sums = step(box[0], batch, keys)
        jax.block_until_ready(sums)

    return time_calls(call, repeats)["median_seconds"]


def run_seconds(num_seeds: int, epochs: int) -> float:
    config = load_config(CONFIGS / "synthetic_t3.py")
    config.train.update(num_seeds=num_seeds, num_epochs=epochs, eval_every=max(epochs // 2, 1))
    with tempfile.TemporaryDirectory() as workdir:
        train_and_evaluate(config, workdir)  # loads (or first generates) the world: not timed
        start = time.perf_counter()
        train_and_evaluate(config, f"{workdir}/timed")
        return time.perf_counter() - start


def measured(seeds: list[int], repeats: int, image: bool = False) -> dict[str, float]:
    """One round: seconds per step of each S (for images, S = 1 and the largest), and of the largest in chunks of 1."""
    largest = seeds[-1]
    times = {str(s): step_seconds(s, repeats, image) for s in ((1, largest) if image else seeds)}
    times[f"{largest}, chunks of 1"] = step_seconds(largest, repeats, image, chunk=1)
    return times


def to_markdown(result: dict) -> str:
    rounds = result["rounds"]
    lines = [
        *header("Seeds as an axis: S seeds in one vmapped train step", result),
        f"The recipe's model (configs/synthetic_t3.py), batch {BATCH} per seed, T = 3, random 3200-d windows; "
        f"{len(rounds)} interleaved rounds.",
        "",
        "| seeds S | s per step, median of rounds (min-max) | per round | time over S = 1, per round |",
        "| --- | --- | --- | --- |",
    ]
    for s in rounds[0]:
        times = [r[s] for r in rounds]
        ratios = " / ".join(f"{r[s] / r['1']:.2f}x" for r in rounds)
        lines.append(f"| {s} | {np.median(times):.3f} ({min(times):.3f}-{max(times):.3f}) | "
                     + " / ".join(f"{t:.3f}" for t in times) + f" | {ratios} |")  # fmt: skip
    image = result["image_rounds"]
    lines += ["", f"The UR5 image model (configs/ur5_t3.py: the conv encoder), batch {BATCH} per seed of 4 random "
              f"128x128 RGB frames, T = 3; {len(image)} interleaved rounds:", "",
              "| seeds S | s per step, per round | time over S = 1, per round |", "| --- | --- | --- |"]  # fmt: skip
    for s in image[0]:
        lines.append(f"| {s} | " + " / ".join(f"{r[s]:.2f}" for r in image) + " | "
                     + " / ".join(f"{r[s] / r['1']:.2f}x" for r in image) + " |")  # fmt: skip
    runs = result["runs"]
    lines += ["", f"Whole training runs on the built-in world ({result['epochs']} epochs, validation and checkpoints "
              "included):", "", "| seeds S | wall time | over S = 1 |", "| --- | --- | --- |"]  # fmt: skip
    for s, seconds in runs.items():
        lines.append(f"| {s} | {seconds:.0f} s | {seconds / runs['1']:.2f}x |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 5])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--epochs", type=int, default=10)
    parser.add_argument("--image-rounds", type=int, default=2)
    args = parser.parse_args()
    seeds = sorted(set([1, *args.seeds]))
    rounds = [measured(seeds, args.repeats) for _ in range(args.rounds)]
    image_rounds = [measured(seeds, args.repeats, image=True) for _ in range(args.image_rounds)]
    runs = {str(s): run_seconds(s, args.epochs) for s in (1, seeds[-1])}
    result = {"machine": machine(), "device": str(jax.devices()[0].device_kind), "repeats": args.repeats,
              "seeds": seeds, "rounds": rounds, "image_rounds": image_rounds, "epochs": args.epochs,
              "runs": runs}  # fmt: skip
    write_results("seeds_throughput", result, to_markdown(result))


if __name__ == "__main__":
    main()
