"""PlaTe on the real-annotation world, T = 4: CrossTask's 2,750 annotated videos (real steps, orders and timings from
crosstask_release/ under --config.data.root) with generated 3200-d features, the paper's random 70/30 split.

    python train.py --config configs/real_annotations_t4.py --config.data.root=DATA_ROOT --workdir workdirs/ra_t4
    python evaluate.py --config configs/real_annotations_t4.py --config.data.root=DATA_ROOT --workdir workdirs/ra_t4

The features (8.5 GB) are generated into the cache (plate_jax.data.cache_root) on first use (about a minute).
Expected with `:plain` (the settings before the recipe; the default recipe is in experiments/results/recipe.md), on
a 2-core CPU: training about 5 minutes, evaluation about 3.5 (DDN's training included). Test SR: PlaTe greedy 6.3 %,
beam 10 6.4 %, beam 10 + prior 7.8 %; DDN (beam 10) 3.8 %, retrieval 0.3 %, random 0.0 %.
"""

from plate_jax.config import real_annotations_config


def get_config(variant: str = ""):
    """variant (--config FILE.py:VARIANT): "" the recipe, "plain" its levers off, or "paper" the paper's training."""
    return real_annotations_config(horizon=4, variant=variant)
