"""PlaTe on the simulated UR5 reaching benchmark, T = 4: 100 rendered expert demonstrations (128x128 RGB, 7 actions),
the image encoder with augmentation (shifts of up to 6 pixels: T = 3's 12 lower validation open-loop success here),
the state head seeing a_t (higher validation open-loop success in two seeds), the best checkpoint picked by its greedy
plans' success on 100 validation episodes in closed loop, and 50 evaluation episodes in closed loop.

    python train.py --config configs/ur5_t4.py --workdir workdirs/ur5_t4
    python evaluate.py --config configs/ur5_t4.py --workdir workdirs/ur5_t4

The demonstrations are rendered on every load (about 40 s). Training 80 epochs takes 30 to 110 minutes on 2 CPU cores
(the VM's speed varies); the evaluation trains DDN the same way, then runs every planner in closed loop (30 to 100
minutes). Expect 52% success for PlaTe (beam 10; 52% greedy, 64% replanning after each step), 48% for DDN (beam 10;
one seed: 60% on another VM), 16% for the MLP read-out of the pixels and about 13% for a random plan, on training
appearances (README, Table II). Over five seeds (config.seed 0 to 4) PlaTe's beam 10 averages 52% and DDN's 55%;
the five planned as one ensemble each (python -m experiments.seed_ensemble), 58% and 64%.
"""

from plate_jax.config import ur5_config


def get_config():
    config = ur5_config(horizon=4)
    config.train.select_on = "open_loop_success"  # the best checkpoint by its greedy plans on 100 validation episodes
    config.train.num_epochs = 80  # validation open-loop success 50 against 40 % at 40 epochs (README, Table II)
    config.model.plate.state_sees_action = True  # validation open-loop success 57 / 57 against 43 / 53 % (seeds 0 / 1)
    return config
