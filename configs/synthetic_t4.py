"""PlaTe on the built-in procedural-video world, T = 4 (generated into the cache on first use; no download).

    python train.py --config configs/synthetic_t4.py --workdir workdirs/synthetic_t4
    python evaluate.py --config configs/synthetic_t4.py --workdir workdirs/synthetic_t4

Expected with the recipe (the default), one seed, on a 2-core CPU: training about 15 minutes. Test SR: PlaTe greedy
40.2 %, beam 10 39.6 %, beam 10 + prior 40.8 %, task-aware beam 10 39.8 %; DDN (beam 10) 16.3 %; ridge read-out
32.1 %, MLP read-out 15.5 % (with the prior, Viterbi 23.2 %), retrieval 1.4 %, random 0.0 %; top-10 SR 80.6 %.
Greedy accuracy 73.8 %, per-sample mIoU 83.2 %. Five seeds (--config.train.num_seeds=5, about 75 minutes on 2 busy
cores, evaluation 17): greedy 38.0 % (the seeds' mean; seeds 36.9-39.2), beam 10 38.8 %, beam 10 + prior 39.3 %, the
seeds' ensemble at beam 10 39.9 % (greedy 40.2 %). Five seeds on world seed 1 (--config.data.world.seed=1
--config.data.features.seed=1; 53 minutes alone): greedy 47.1 %, beam 10 48.4 %. Round 3, the recipe before the goal
state in every token (--config.model.plate.goal_input=False): PlaTe greedy 36.5 %, beam 10 37.4 %; five seeds:
greedy 34.8 % (the seeds' mean; seeds 32.9-36.3), beam 10 35.7 %, the seeds' ensemble at beam 10 37.6 %. Round 2,
round 3 before action dropout (also --config.train.action_dropout=0.0): PlaTe greedy 32.6 %, beam 10 33.4 %. `:plain`
(the settings before the recipe): PlaTe greedy 13.6 %, beam 10 + prior 16.2 %. `:paper` (the paper's training, about
22 minutes on 2 busy cores): PlaTe greedy 13.3 %, beam 10 14.0 %, beam 10 + prior 15.0 %; DDN (beam 10) 5.6 %.
"""

from plate_jax.config import synthetic_config


def get_config(variant: str = ""):
    """variant (--config FILE.py:VARIANT): "" the recipe, "plain" its levers off, or "paper" the paper's training."""
    return synthetic_config(horizon=4, variant=variant)
