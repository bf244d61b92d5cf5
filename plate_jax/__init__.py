"""plate-jax: PlaTe, the Planning Transformer (Sun et al., RA-L 2022), in JAX/Flax.

The shape legend. Array names carry their axes in order, as `logits_BxTxV` or `cache_k_KxHxLxDh`; one letter means
one thing across the package:

    B  batch (trajectories, windows or frames)    N  observations of a window, T + 1: o_1..o_T, then the goal o_g
    T  horizon, the actions to plan               O  observation features (a feature vector's entries)
    S  latent state size (the paper's L_s)        V  actions (the vocabulary)
    K  beams                                      H  attention heads
    Dh attention head width                       D  model width (d_model)
    F  hidden width (the encoder's, an MLP's)     Fm a transformer block's MLP width
    Q  tokens in one call of the model            L  key-value cache length (keys attended over)
    R  bootstrap resamples                        G  groups of samples resampled together (videos, batches)
    W  windows of a video                         A  annotated segments (steps) of a video
    U  seconds of a video                         J  tasks
    E  evaluation episodes                        Z  directions of the generated appearance offsets
    M  scene shapes of one kind (renderer)        Y, X, C  image rows, columns and channels

A trained run plans from other JAX code with no dataset: planner = load_planner(WORKDIR), then
planner(obs_start, obs_goal, beam_size=3) -> Plan, inside the caller's jax.jit too (plate_jax.planner).
"""

from plate_jax.config import base_config
from plate_jax.data.crosstask import load_release
from plate_jax.data.pipeline import PlanningSet, batches
from plate_jax.data.splits import make_split
from plate_jax.data.windows import build_windows
from plate_jax.models import DDN, PlanningTransformer, make_model
from plate_jax.planner import Planner, SearchOptions, load_planner
from plate_jax.planning import Beams, Plan, beam_search, plan, transition_log_prior
from plate_jax.steps import TrainState, train_step
from plate_jax.training import train_and_evaluate

__all__ = [
    "DDN",
    "Beams",
    "Plan",
    "Planner",
    "PlanningSet",
    "PlanningTransformer",
    "SearchOptions",
    "TrainState",
    "base_config",
    "batches",
    "beam_search",
    "build_windows",
    "load_planner",
    "load_release",
    "make_model",
    "make_split",
    "plan",
    "train_and_evaluate",
    "train_step",
    "transition_log_prior",
]
