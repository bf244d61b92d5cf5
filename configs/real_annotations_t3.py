"""PlaTe on the real-annotation world, T = 3: CrossTask's 2,750 annotated videos (real steps, orders and timings from
crosstask_release/ under --config.data.root) with generated 3200-d features, the paper's random 70/30 split.

    python train.py --config configs/real_annotations_t3.py --config.data.root=DATA_ROOT --workdir workdirs/ra_t3
    python evaluate.py --config configs/real_annotations_t3.py --config.data.root=DATA_ROOT --workdir workdirs/ra_t3

The features (8.5 GB) are generated into the cache (plate_jax.data.cache_root) on first use (about a minute).
Expected with the recipe (the default), one seed: test SR PlaTe greedy 53.3 %, beam 10 53.6 %, beam 10 + prior 53.9 %,
task-aware beam 10 53.5 %; DDN (beam 10) 19.0 %; ridge read-out 45.6 %, MLP read-out 35.4 % (with the prior, Viterbi
37.0 %), retrieval 0.6 %, random 0.0 %; top-10 SR 94.0 %, calibrated ECE 3.2 %. Training about 23 minutes and
evaluation about 17 on 2 cores. Five seeds (--config.train.num_seeds=5, about 80 minutes alone, evaluation 44): greedy
53.7 % (the seeds' mean; seeds 52.8-54.4), beam 10 53.9 %, the seeds' ensemble at beam 10 54.4 % (greedy 54.2 %).
Round 3, the recipe before the goal state in every token (--config.model.plate.goal_input=False): PlaTe greedy 51.7 %,
beam 10 52.1 %; five seeds (also --config.train.num_seeds=5, about 65 minutes alone, evaluation about 40): greedy
51.5 % (the seeds' mean; seeds 51.2-52.0), beam 10 52.0 %, the seeds' ensemble at beam 10 52.9 %. Round 2, round 3
before action dropout (also --config.train.action_dropout=0.0): PlaTe greedy 50.8 %, beam 10 51.1 %; five seeds greedy
51.4 %. With `:plain` (the settings before the recipe): PlaTe greedy 14.9 %, beam 10 + prior 17.8 %. With `:paper`
(the paper's training, about 35 minutes on 2 busy cores, evaluation 20): PlaTe greedy 16.3 %, beam 10 16.3 %, beam 10
+ prior 17.3 %; DDN (beam 10) 16.1 %.
"""

from plate_jax.config import real_annotations_config


def get_config(variant: str = ""):
    """variant (--config FILE.py:VARIANT): "" the recipe, "plain" its levers off, or "paper" the paper's training."""
    return real_annotations_config(horizon=3, variant=variant)
