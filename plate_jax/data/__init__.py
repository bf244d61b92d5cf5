"""Data sources, all producing train / validation / test PlanningSets (see pipeline.PlanningSet)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
import tempfile
from pathlib import Path

from plate_jax.data import crosstask, synthetic, ur5
from plate_jax.data.pipeline import LoadReport, PlanningSet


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


def load_datasets(data) -> Datasets:
    """The planning sets a `config.data` block describes: source crosstask (a release on disk), synthetic (a
    generated world, or generated features on the real annotations of `data.annotations`) or ur5 (the simulator)."""
    if data.source == "ur5":
        return Datasets(*ur5.load(data))
    features_dir = data.features_dir or None
    if data.source == "synthetic" and data.annotations:
        root = Path(data.annotations)
        features_dir = generated_features(root, synthetic.FeatureConfig(**data.features), Path(data.cache_dir))
    elif data.source == "synthetic":
        root = synthetic_world(data)
    elif data.source == "crosstask":
        if not data.root:
            raise ValueError(CROSSTASK_HELP)
        root = Path(data.root)
    else:
        raise ValueError(f"config.data.source must be 'crosstask', 'synthetic' or 'ur5', got {data.source!r}")
    release = crosstask.load_release(root, features_dir=features_dir, vocabulary=data.vocabulary)
    split = crosstask.make_split(
        release,
        data.split,
        seed=data.split_seed,
        test_fraction=data.test_fraction,
        val_fraction=data.val_fraction,
        train_file=data.train_file or None,
        test_file=data.test_file or None,
    )
    sets = {
        part: crosstask.build_windows(release, getattr(split, part), data.horizon, delta=data.delta)
        for part in ("train", "val", "test")
    }
    report = release.report.merged(split.report)
    for planning_set in sets.values():
        report = report.merged(planning_set.report)
    return Datasets(**sets, report=report)


def synthetic_world(data) -> Path:
    """The world `data.world` / `data.features` describe, generated into data.cache_dir on first use."""
    world = synthetic.WorldConfig(**data.world)
    features = synthetic.FeatureConfig(**data.features)
    key = json.dumps([dataclasses.asdict(world), dataclasses.asdict(features)], sort_keys=True)
    root = Path(data.cache_dir) / f"synthetic-{hashlib.sha256(key.encode()).hexdigest()[:12]}"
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
        cache_dir.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=cache_dir))
        try:
            synthetic.synthesize_features(annotations_root, staging, features, progress=True)
            synthetic.publish(staging, out)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
    return out
