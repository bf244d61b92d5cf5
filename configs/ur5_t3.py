"""PlaTe on the simulated UR5 reaching benchmark, T = 3: 100 rendered expert demonstrations (128x128 RGB, 7 actions),
the image encoder, and 50 evaluation episodes in closed loop.

    python train.py --config configs/ur5_t3.py --workdir workdirs/ur5_t3

The demonstrations are rendered on every load (about 40 s on 2 CPU cores).
"""

from plate_jax.config import ur5_config


def get_config():
    return ur5_config(horizon=3)
