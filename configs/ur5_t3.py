"""PlaTe on the simulated UR5 reaching benchmark, T = 3: 100 rendered expert demonstrations (128x128 RGB, 7 actions),
the image encoder with augmentation (shifts of up to 12 pixels, chosen on validation), the best checkpoint picked
by its greedy plans' success on 100 validation episodes in closed loop, and 50 evaluation episodes in closed loop.

    python train.py --config configs/ur5_t3.py --workdir workdirs/ur5_t3
    python evaluate.py --config configs/ur5_t3.py --workdir workdirs/ur5_t3

The demonstrations are rendered on every load (about 40 s). Training 80 epochs takes 35 to 70 minutes on 2 CPU cores
(the VM's speed varies); the evaluation trains DDN the same way, then runs every planner in closed loop (35 to 45
minutes). PlaTe and DDN plan with their parameters' moving average (train.ema_decay). Expect 60% success for PlaTe
(beam 10; 60% greedy, 78% replanning after each step), 58% for DDN (beam 10), 24% for the MLP read-out of the pixels
and about 21% for a random plan, on training appearances (README, Table II; one seed is noisy: five seeds,
--config.train.num_seeds=5, give PlaTe 65.2% at beam 10 and 66.0% greedy as their mean).
"""

from plate_jax.config import ur5_config


def get_config():
    config = ur5_config(horizon=3)
    config.train.augment_shift = 12  # validation SR 21.2 against 18.0 at 6 (README, "The recipe's ablation")
    config.train.select_on = "open_loop_success"  # the best checkpoint by its greedy plans on 100 validation episodes
    config.train.num_epochs = 80  # five seeds' validation open-loop success: 65.6 % over epochs 45-80, 63.2 at 40
    config.train.ema_decay = 0.999  # plan with the moving average: higher validation success at 7 of 8 checkpoints
    return config
