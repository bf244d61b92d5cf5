"""plate-jax: PlaTe, the Planning Transformer (Sun et al., RA-L 2022), in JAX/Flax."""

from plate_jax.config import base_config
from plate_jax.data.crosstask import build_windows, load_release, make_split
from plate_jax.data.pipeline import PlanningSet, batches
from plate_jax.model import PlanningTransformer
from plate_jax.planning import Beams, Plan, beam_search, plan, transition_log_prior
from plate_jax.training import TrainState, train_and_evaluate, train_step

__all__ = [
    "Beams",
    "Plan",
    "PlanningSet",
    "PlanningTransformer",
    "TrainState",
    "base_config",
    "batches",
    "beam_search",
    "build_windows",
    "load_release",
    "make_split",
    "plan",
    "train_and_evaluate",
    "train_step",
    "transition_log_prior",
]
