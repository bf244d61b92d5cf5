"""Load time, peak memory and window counts of the real-annotation world: CrossTask's 2,750 annotated videos with
generated 3200-d features (about 8.5 GB), under every split protocol, for T = 3 and 4.

    python -m benchmarks.load_release --root DATA_ROOT [--cache-dir DIR]

Generates the features on first use (the cache configs/real_annotations_t*.py use). The measurement runs in a fresh
process so its peak RSS is the loader's own.
Writes benchmarks/results/load_release.{json,md}.
"""

import argparse
import multiprocessing
import resource
import time
from pathlib import Path

from benchmarks.common import machine, write_results
from plate_jax.data import cache_root, crosstask, generated_features, splits, synthetic
from plate_jax.data.windows import build_windows


def measure(shared: Path, features: Path) -> dict:
    start = time.perf_counter()
    release = crosstask.load_release(shared, features_dir=features)
    load_seconds = time.perf_counter() - start
    files = shared / "crosstask_splits"
    protocols = {
        "random 70/30 (paper)": splits.make_split(release, "random", seed=0),
        "official videos_val.csv": splits.make_split(release, "official"),
        "PDPP split files": splits.make_split(
            release, "file", train_file=files / "pdpp_train_list.json", test_file=files / "pdpp_test_list.json"
        ),
        "PlaTe split files": splits.make_split(
            release, "file", train_file=files / "plate_train.csv", test_file=files / "plate_test.csv"
        ),
    }
    counts, window_seconds, num_windows = {}, 0.0, 0
    for name, split in protocols.items():
        for horizon in (3, 4):
            row = {}
            for part in ("train", "val", "test"):
                start = time.perf_counter()
                windows = build_windows(release, getattr(split, part), horizon)
                window_seconds += time.perf_counter() - start
                num_windows += len(windows)
                row[part] = {"videos": len(getattr(split, part)), "windows": len(windows)}
            counts[f"{name}, T={horizon}"] = row
    return {
        "videos": len(release.videos),
        "feature_dim": release.feature_dim,
        "load_release_seconds": load_seconds,
        "build_windows_seconds": window_seconds,
        "windows_per_second": num_windows / window_seconds,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "counts": counts,
        "report": str(release.report).replace(str(shared), "DATA_ROOT").replace(str(features), "FEATURES"),
    }


def to_markdown(result: dict) -> str:
    lines = [
        f"# Loading the real-annotation world ({result['videos']} videos, D = {result['feature_dim']})",
        "",
        f"Machine: {result['machine']}. Page cache warm (features just written).",
        "",
        f"- load_release (annotations + feature headers): {result['load_release_seconds']:.2f} s",
        f"- build_windows, all protocols and horizons: {result['build_windows_seconds']:.1f} s, "
        f"{result['windows_per_second']:.0f} windows/s",
        f"- peak RSS of the measuring process: {result['peak_rss_mib']:.0f} MiB",
        "",
        "| protocol, horizon | train videos / windows | validation | test |",
        "| --- | --- | --- | --- |",
    ]
    for name, row in result["counts"].items():
        cells = [f"{row[p]['videos']} / {row[p]['windows']}" for p in ("train", "val", "test")]
        lines.append(f"| {name} | {' | '.join(cells)} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=Path, required=True, help="DATA_ROOT holding crosstask_release/")
    parser.add_argument("--cache-dir", default="", help="the world cache (default: plate_jax.data.cache_root)")
    args = parser.parse_args()
    start = time.perf_counter()
    features = generated_features(args.root, synthetic.FeatureConfig(), cache_root(args.cache_dir))
    generation_seconds = time.perf_counter() - start
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        result = pool.apply(measure, (args.root, features))
    result["generation_seconds"] = generation_seconds
    result["machine"] = machine()
    write_results("load_release", result, to_markdown(result))


if __name__ == "__main__":
    main()
