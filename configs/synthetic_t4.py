"""PlaTe on the built-in procedural-video world, T = 4 (generated into data/ on first use; no download).

    python train.py --config configs/synthetic_t4.py --workdir workdirs/synthetic_t4
    python evaluate.py --config configs/synthetic_t4.py --workdir workdirs/synthetic_t4

Expected on a 2-core CPU: training about 4.5 minutes, evaluation about 2. Test SR: PlaTe greedy 13.3 %, beam 10
13.4 %, beam 10 + prior 14.3 %; DDN (beam 10) 3.8 %, retrieval 1.4 %, random 0.0 %. Greedy accuracy 43.2 %,
per-sample mIoU 61.4 %.
"""

from plate_jax.config import synthetic_config


def get_config():
    return synthetic_config(horizon=4)
