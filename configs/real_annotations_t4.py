"""PlaTe on the real-annotation world, T = 4: CrossTask's 2,750 annotated videos (real steps, orders and timings from
crosstask_release/ under --config.data.root) with generated 3200-d features, the paper's random 70/30 split.

    python train.py --config configs/real_annotations_t4.py --config.data.root=DATA_ROOT --workdir workdirs/ra_t4
    python evaluate.py --config configs/real_annotations_t4.py --config.data.root=DATA_ROOT --workdir workdirs/ra_t4

The features (8.5 GB) are generated into the cache (plate_jax.data.cache_root) on first use (about a minute).
Expected with the recipe (the default), one seed: test SR PlaTe greedy 30.5 %, beam 10 31.5 %, beam 10 + prior 31.6 %,
task-aware beam 10 31.4 %; DDN (beam 10) 9.3 %; ridge read-out 22.1 %, MLP read-out 14.9 % (with the prior, Viterbi
17.4 %), retrieval 0.3 %, random 0.0 %; top-10 SR 73.9 %. Training about 38 minutes (beside a test run) and evaluation
about 20 on 2 busy cores. Five seeds (--config.train.num_seeds=5; 1.0-1.6 s per step alone, about 2 h for the 5,080
steps, evaluation 22 minutes with --config.eval.ddn=False): greedy 30.5 % (the mean of the seeds), beam 10 31.4 %,
ensemble of 5 at beam 10 31.8 %; ridge read-out 22.1 %. Round 3, the recipe before the goal state in every token
(--config.model.plate.goal_input=False): PlaTe greedy 28.4 %, beam 10 29.4 %. Round 2, round 3 before action dropout
(also --config.train.action_dropout=0.0): PlaTe greedy 27.3 %, beam 10 28.7 %; five seeds (--config.train.num_seeds=5;
about 1.3 s per step alone, 1 h 42 min for 4,826 of the 5,080 steps, and 53 minutes of evaluation): greedy 27.6 % (the
mean of the seeds), beam 10 28.6 %, ensemble of 5 at beam 10 29.4 %; ridge read-out 22.1 %. With `:plain` (the
settings before the recipe): PlaTe greedy 6.3 %, beam 10 + prior 7.8 %. With `:paper` (the paper's training, 38
minutes alone, evaluation 15): PlaTe greedy 9.0 %, beam 10 9.2 %, beam 10 + prior 9.4 %; DDN (beam 10) 4.6 %.
"""

from plate_jax.config import real_annotations_config


def get_config(variant: str = ""):
    """variant (--config FILE.py:VARIANT): "" the recipe, "plain" its levers off, or "paper" the paper's training."""
    return real_annotations_config(horizon=4, variant=variant)
