"""PlaTe on the simulated UR5 reaching benchmark, T = 4: 100 rendered expert demonstrations (128x128 RGB, 7 actions),
the image encoder with augmentation, and 50 evaluation episodes in closed loop.

    python train.py --config configs/ur5_t4.py --workdir workdirs/ur5_t4
    python evaluate.py --config configs/ur5_t4.py --workdir workdirs/ur5_t4

The demonstrations are rendered on every load (about 40 s). Training takes 25 to 55 minutes on 2 CPU cores (the VM's
speed varies). Expect 38% success for PlaTe (beam 10; 60% replanning after each step), 8% for DDN and about 13% for
a random plan, on training appearances (README, Table II).
"""

from plate_jax.config import ur5_config


def get_config():
    return ur5_config(horizon=4)
