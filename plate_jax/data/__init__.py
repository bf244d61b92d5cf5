"""Data sources, all producing train / validation / test PlanningSets (see pipeline.PlanningSet)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path

from plate_jax.data import crosstask, splits, synthetic, ur5
from plate_jax.data.pipeline import LoadReport, PlanningSet
from plate_jax.data.windows import build_windows


@dataclasses.dataclass(frozen=True)
class Datasets:
    train: PlanningSet
    val: PlanningSet
    test: PlanningSet
    report: LoadReport
    val_episodes: tuple | None = None  # ur5: the closed-loop validation episodes, appearances (ur5.evaluation_setup)


CROSSTASK_RELEASE = (
    "DATA_ROOT, a folder holding crosstask_release/ as CrossTask's crosstask_release.zip unpacks "
    "(https://github.com/DmZhukov/CrossTask)"
)
CROSSTASK_HELP = (
    f"the CrossTask configs need --config.data.root=DATA_ROOT: {CROSSTASK_RELEASE}, and crosstask_features/ beside "
    "it (crosstask_features.zip). Without a download, run the built-in world instead: "
    "python train.py --config configs/synthetic_t3.py --workdir DIR"
)
REAL_ANNOTATIONS_HELP = (
    f"the real-annotation configs need --config.data.root=DATA_ROOT: {CROSSTASK_RELEASE}; its features are generated. "
    "Without it, run the built-in world instead: python train.py --config configs/synthetic_t3.py --workdir DIR"
)
SOURCES = ("crosstask", "synthetic", "real_annotations", "ur5")


def load_datasets(data_config) -> Datasets:
    """The planning sets a `config.data` block describes: source crosstask (a release on disk), synthetic (a
    generated world), real_annotations (a release's annotations with generated features) or ur5 (the simulator)."""
    if data_config.source == "ur5":
        return Datasets(*ur5.load(data_config))
    if data_config.source not in SOURCES:
        raise ValueError(f"config.data.source must be one of {SOURCES}, got {data_config.source!r}")
    features_dir = data_config.features_dir or None
    if data_config.source == "synthetic":
        root = synthetic_world(data_config)
    else:
        help_text = CROSSTASK_HELP if data_config.source == "crosstask" else REAL_ANNOTATIONS_HELP
        if not data_config.root:
            raise ValueError(help_text)
        root = Path(data_config.root)
        try:
            crosstask.release_dir(root)  # named before any feature is generated
        except FileNotFoundError as error:
            raise FileNotFoundError(f"{error}. {help_text}") from None
    if data_config.source == "real_annotations":
        features_dir = generated_features(
            root, synthetic.FeatureConfig(**data_config.features), cache_root(data_config.cache_dir)
        )
    release = crosstask.load_release(root, features_dir=features_dir, vocabulary=data_config.vocabulary)
    split = splits.make_split(
        release,
        data_config.split,
        seed=data_config.split_seed,
        test_fraction=data_config.test_fraction,
        val_fraction=data_config.val_fraction,
        train_file=data_config.train_file or None,
        test_file=data_config.test_file or None,
    )
    jitter = tuple(float(sign * k) for k in range(1, data_config.jitter + 1) for sign in (-1, 1))
    sets = {
        part: build_windows(
            release,
            getattr(split, part),
            data_config.horizon,
            delta=data_config.delta,
            jitter=jitter if part == "train" else (),
        )
        for part in ("train", "val", "test")
    }
    report = release.report.merged(split.report)
    for planning_set in sets.values():
        report = report.merged(planning_set.report)
    return Datasets(**sets, report=report)


def cache_root(cache_dir: str = "") -> Path:
    """Where generated worlds and features are cached: `cache_dir` when given, else $PLATE_JAX_CACHE, else
    ~/.cache/plate-jax; one place whatever the current directory."""
    return Path(cache_dir or os.environ.get("PLATE_JAX_CACHE") or Path.home() / ".cache" / "plate-jax").expanduser()


def synthetic_world(data_config) -> Path:
    """The world a config.data block's `world` and `features` describe, generated into its cache_dir on first use."""
    world = synthetic.WorldConfig(**data_config.world)
    features = synthetic.FeatureConfig(**data_config.features)
    key = json.dumps([dataclasses.asdict(world), dataclasses.asdict(features)], sort_keys=True)
    root = cache_root(data_config.cache_dir) / f"synthetic-{hashlib.sha256(key.encode()).hexdigest()[:12]}"
    if not root.exists():
        print(f"generating the synthetic world into {root} (first use)")
        synthetic.generate_world(root, world, features)
    return root


def generated_features(annotations_root: Path, features: synthetic.FeatureConfig, cache_dir: Path) -> Path:
    """Generated features for every annotated video of a release (real steps, generated looks), cached on first use."""
    key = json.dumps([str(annotations_root.resolve()), dataclasses.asdict(features)], sort_keys=True)
    out = cache_dir / f"features-{hashlib.sha256(key.encode()).hexdigest()[:12]}"
    if not out.exists():
        print(f"generating features for the annotations in {annotations_root} into {out} (first use)")
        with synthetic.staged(out) as staging:
            synthetic.synthesize_features(annotations_root, staging, features, progress=True)
    return out
