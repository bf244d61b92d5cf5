"""PlaTe on the built-in procedural-video world, T = 3 (generated into data/ on first use; no download).

    python train.py --config configs/synthetic_t3.py --workdir workdirs/synthetic_t3
    python evaluate.py --config configs/synthetic_t3.py --workdir workdirs/synthetic_t3

Expected on a 2-core CPU: training about 3 minutes, evaluation about 1.5 (DDN's training included). Test SR: PlaTe
greedy 22.4 %, beam 10 22.7 %, beam 10 + prior 23.3 %; DDN (beam 10) 10.4 %, retrieval 2.5 %, random 0.0 %.
Greedy accuracy 47.8 %, per-sample mIoU 58.3 %.
"""

from plate_jax.config import synthetic_config


def get_config(variant: str = ""):
    """variant: "" (the README's tables), "recipe" (the candidate recipe) or "paper" (--config FILE.py:VARIANT)."""
    return synthetic_config(horizon=3, variant=variant)
