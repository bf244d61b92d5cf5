"""The planners that train with PlaTe's loss and plan with its beam search, built from their config blocks."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import ml_collections

from plate_jax.models.ddn import DDN
from plate_jax.models.encoders import EncoderConfig
from plate_jax.models.ensemble import Ensemble
from plate_jax.models.plate import PlanningTransformer

__all__ = ["DDN", "EncoderConfig", "Ensemble", "PlanningTransformer", "Trained", "make_model"]
KINDS = ("plate", "ddn")


class Trained(NamedTuple):
    """A trained planner: the module, the variables of each seed ({"params": ...}) and the checkpoint step (each
    run's, for seeds trained as separate runs)."""

    model: PlanningTransformer | DDN
    seeds: list[dict]
    step: int | list[int]

    @property
    def ensemble(self) -> tuple[Ensemble, dict]:
        """The seeds as one planner, and its variables (the seeds' parameters stacked)."""
        stacked = jax.tree.map(lambda *x: jnp.stack(x), *(variables["params"] for variables in self.seeds))
        return Ensemble(self.model), {"params": stacked}


def make_model(config: ml_collections.ConfigDict, num_actions: int) -> PlanningTransformer | DDN:
    """The planner config.model.kind names, from its own block (config.model.plate or .ddn) and the shared
    encoder block (config.model.encoder)."""
    m = config.model
    encoder = EncoderConfig(**m.encoder)
    if m.kind == "plate":
        return PlanningTransformer(num_actions, config.data.horizon, encoder, **m.plate)
    if m.kind == "ddn":
        return DDN(num_actions, encoder, **m.ddn)
    raise ValueError(f"config.model.kind must be one of {KINDS}, got {m.kind!r}")
