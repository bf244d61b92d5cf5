"""End to end: the paper's full training (configs/crosstask_t3.py:paper: T = 3, 200 epochs, Adam 1e-4, batch 64) on
the real-annotation world at CrossTask's size (all 2,750 annotated videos of CrossTask's release under DATA_ROOT,
generated 3200-d features), timed from the call to the written results: data loading, training, validation every 10
epochs, checkpoints, and the final validation and test planning.

    python -m benchmarks.end_to_end --root DATA_ROOT [--workdir workdirs/end_to_end_t3] [--epochs 200]

The features are generated into the cache (plate_jax.data.cache_root) first if they are not there (once; not timed).
The workdir is emptied first so nothing resumes. Writes benchmarks/results/end_to_end.{json,md}.
"""

import argparse
import shutil
import time
from pathlib import Path

import jax

from benchmarks.common import load_config, machine, peak_rss_mib, write_results
from plate_jax.data import cache_root, generated_features, synthetic
from plate_jax.training import train_and_evaluate

CONFIGS = Path(__file__).parent.parent / "configs"


def to_markdown(r: dict) -> str:
    test = r["results"]["test"]
    return "\n".join([
        "# End to end: the paper's training on the real-annotation world",
        "",
        f"Machine: {r['machine']}, {r['device']}. {r['epochs']} epochs of {r['results']['steps_per_epoch']} steps "
        f"(batch {r['batch_size']}, {r['results']['num_train_windows']:,} training windows, T = 3).",
        "",
        "| wall time | data loading | training loop (incl. validation, checkpoints) | samples/s in the loop | "
        "test SR (greedy) | peak RSS |",
        "| --- | --- | --- | --- | --- | --- |",
        f"| {r['wall_seconds'] / 60:.1f} min | {r['results']['load_seconds']:.1f} s | "
        f"{r['results']['train_seconds'] / 60:.1f} min | {r['results']['train_samples_per_second']:,.0f} | "
        f"{100 * test['sr']:.1f}% | {r['peak_rss_mib']:,.0f} MiB |",
        "",
    ])  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", required=True, help="DATA_ROOT holding crosstask_release/ (CrossTask's annotations)")
    parser.add_argument("--workdir", default="workdirs/end_to_end_t3")
    parser.add_argument("--epochs", type=int, default=200)
    args = parser.parse_args()
    config = load_config(CONFIGS / "crosstask_t3.py", "paper")
    config.data.source, config.data.root = "real_annotations", args.root
    config.train.num_epochs = args.epochs
    features = synthetic.FeatureConfig(**config.data.features)
    generated_features(Path(args.root), features, cache_root(config.data.cache_dir))
    shutil.rmtree(args.workdir, ignore_errors=True)
    start = time.perf_counter()
    results = train_and_evaluate(config, args.workdir)
    result = {
        "machine": machine(),
        "device": str(jax.devices()[0].device_kind),
        "epochs": args.epochs,
        "batch_size": config.train.batch_size,
        "wall_seconds": time.perf_counter() - start,
        "peak_rss_mib": peak_rss_mib(),
        "results": results,
    }
    write_results("end_to_end", result, to_markdown(result))


if __name__ == "__main__":
    main()
