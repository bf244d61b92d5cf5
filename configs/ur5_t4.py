"""PlaTe on the simulated UR5 reaching benchmark, T = 4: 100 rendered expert demonstrations (128x128 RGB, 7 actions),
the image encoder with augmentation, and 50 evaluation episodes in closed loop.

    python train.py --config configs/ur5_t4.py --workdir workdirs/ur5_t4
    python evaluate.py --config configs/ur5_t4.py --workdir workdirs/ur5_t4

The demonstrations are rendered on every load (about 40 s). Training takes about 25 minutes on 2 CPU cores. Expect
about 42% success for PlaTe (beam 10; about 62% replanning after each step) and about 13% for a random plan, on
training appearances (README, Table II).
"""

from plate_jax.config import ur5_config


def get_config():
    return ur5_config(horizon=4)
