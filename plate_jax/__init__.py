"""plate-jax: PlaTe, the Planning Transformer (Sun et al., RA-L 2022), in JAX/Flax."""

from plate_jax.config import base_config
from plate_jax.data.crosstask import build_windows, load_release, make_split
from plate_jax.data.pipeline import PlanningSet, batches
from plate_jax.model import PlanningTransformer
from plate_jax.planning import Plan, greedy_plan
from plate_jax.training import TrainState, train_and_evaluate, train_step

__all__ = [
    "Plan",
    "PlanningSet",
    "PlanningTransformer",
    "TrainState",
    "base_config",
    "batches",
    "build_windows",
    "greedy_plan",
    "load_release",
    "make_split",
    "train_and_evaluate",
    "train_step",
]
