"""PlaTe on the built-in procedural-video world, T = 4 (generated into data/ on first use; no download).

    python train.py --config configs/synthetic_t4.py --workdir workdirs/synthetic_t4
    python evaluate.py --config configs/synthetic_t4.py --workdir workdirs/synthetic_t4

Expected on a 2-core CPU: training about 3 minutes, evaluation about 1.5. Test SR: PlaTe greedy 13.6 %, beam 10
14.0 %, beam 10 + prior 16.2 %; DDN (beam 10) 4.0 %, retrieval 1.4 %, random 0.0 %. Greedy accuracy 44.8 %,
per-sample mIoU 64.5 %.
"""

from plate_jax.config import synthetic_config


def get_config(variant: str = ""):
    """variant: "" (the README's tables), "recipe" (the candidate recipe) or "paper" (--config FILE.py:VARIANT)."""
    return synthetic_config(horizon=4, variant=variant)
