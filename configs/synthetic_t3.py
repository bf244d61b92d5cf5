"""PlaTe on the built-in procedural-video world, T = 3 (generated into data/ on first use; no download).

    python train.py --config configs/synthetic_t3.py --workdir workdirs/synthetic_t3
    python evaluate.py --config configs/synthetic_t3.py --workdir workdirs/synthetic_t3

Expected on a 2-core CPU: training about 3.5 minutes, evaluation about 2 (DDN's training included). Test SR: PlaTe
greedy 26.0 %, beam 10 26.3 %, beam 10 + prior 26.8 %; DDN (beam 10) 10.4 %, retrieval 2.5 %, random 0.0 %.
Greedy accuracy 54.0 %, per-sample mIoU 64.1 %.
"""

from plate_jax.config import synthetic_config


def get_config():
    return synthetic_config(horizon=3)
