"""PlaTe on the built-in procedural-video world, T = 3 (generated into the cache on first use; no download).

    python train.py --config configs/synthetic_t3.py --workdir workdirs/synthetic_t3
    python evaluate.py --config configs/synthetic_t3.py --workdir workdirs/synthetic_t3

Expected with the recipe (the default), one seed: test SR PlaTe greedy 59.7 %, beam 10 59.9 %, beam 10 + prior 60.5 %,
task-aware beam 10 59.9 %; DDN (beam 10) 27.4 %; ridge read-out 51.0 %, MLP read-out 25.7 % (with the prior, Viterbi
33.9 %), retrieval 2.5 %, random 0.0 %; top-10 SR 94.0 %. Greedy accuracy 84.2 %, per-sample mIoU 82.8 %. Training
about 12 minutes on 2 cores. Five seeds (--config.train.num_seeds=5, about an hour on 2 busy cores, evaluation 16
minutes): greedy 60.1 % (the seeds' mean; seeds 59.7-60.6), beam 10 60.4 %, the seeds' ensemble at beam 10 61.7 %
(greedy 61.2 %). Round 3, the recipe before the goal state in every token (--config.model.plate.goal_input=False):
PlaTe greedy 58.8 %, beam 10 58.8 %; five seeds: greedy 58.5 % (the seeds' mean; seeds 58.0-59.0), beam 10 58.9 %, the
seeds' ensemble at beam 10 59.8 %. Round 2, round 3 before action dropout (also --config.train.action_dropout=0.0):
PlaTe greedy 56.4 %, beam 10 56.8 %. `:plain` (the settings before the recipe): PlaTe greedy 22.4 %. `:paper` (the
paper's training, about 20 minutes on 2 busy cores): PlaTe greedy 22.2 %, beam 10 22.4 %, beam 10 + prior 22.5 %; DDN
(beam 10) 11.3 %.
"""

from plate_jax.config import synthetic_config


def get_config(variant: str = ""):
    """variant (--config FILE.py:VARIANT): "" the recipe, "plain" its levers off, or "paper" the paper's training."""
    return synthetic_config(horizon=3, variant=variant)
