"""Data sources, all producing train / validation / test PlanningSets (see pipeline.PlanningSet)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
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


CROSSTASK_HELP = (
    "the CrossTask configs need --config.data.root=DATA_ROOT, a folder holding crosstask_release/ and "
    "crosstask_features/ as CrossTask's zips unpack (https://github.com/DmZhukov/CrossTask). Without a download, "
    "run the built-in world instead: python train.py --config configs/synthetic_t3.py --workdir DIR"
)


def load_datasets(data_config) -> Datasets:
    """The planning sets a `config.data` block describes: source crosstask (a release on disk), synthetic (a
    generated world, or generated features on the real annotations of its `annotations`) or ur5 (the simulator)."""
    if data_config.source == "ur5":
        return Datasets(*ur5.load(data_config))
    features_dir = data_config.features_dir or None
    if data_config.source == "synthetic" and data_config.annotations:
        root = Path(data_config.annotations)
        features_dir = generated_features(
            root, synthetic.FeatureConfig(**data_config.features), Path(data_config.cache_dir)
        )
    elif data_config.source == "synthetic":
        root = synthetic_world(data_config)
    elif data_config.source == "crosstask":
        if not data_config.root:
            raise ValueError(CROSSTASK_HELP)
        root = Path(data_config.root)
    else:
        raise ValueError(f"config.data.source must be 'crosstask', 'synthetic' or 'ur5', got {data_config.source!r}")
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


def synthetic_world(data_config) -> Path:
    """The world a config.data block's `world` and `features` describe, generated into its cache_dir on first use."""
    world = synthetic.WorldConfig(**data_config.world)
    features = synthetic.FeatureConfig(**data_config.features)
    key = json.dumps([dataclasses.asdict(world), dataclasses.asdict(features)], sort_keys=True)
    root = Path(data_config.cache_dir) / f"synthetic-{hashlib.sha256(key.encode()).hexdigest()[:12]}"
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
