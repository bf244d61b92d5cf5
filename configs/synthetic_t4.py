"""PlaTe on the built-in procedural-video world, T = 4 (generated into the cache on first use; no download).

    python train.py --config configs/synthetic_t4.py --workdir workdirs/synthetic_t4
    python evaluate.py --config configs/synthetic_t4.py --workdir workdirs/synthetic_t4

The recipe (the default) is not yet measured at T = 4. Expected with `:plain` (the settings before the recipe), on a
2-core CPU: training about 3 minutes, evaluation about 1.5. Test SR: PlaTe greedy 13.6 %, beam 10
14.0 %, beam 10 + prior 16.2 %; DDN (beam 10) 4.0 %, retrieval 1.4 %, random 0.0 %. Greedy accuracy 44.8 %,
per-sample mIoU 64.5 %.
"""

from plate_jax.config import synthetic_config


def get_config(variant: str = ""):
    """variant (--config FILE.py:VARIANT): "" the recipe, "plain" its levers off, or "paper" the paper's training."""
    return synthetic_config(horizon=4, variant=variant)
