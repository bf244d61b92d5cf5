"""The planners that train with PlaTe's loss and plan with its beam search, built from their config blocks."""

from __future__ import annotations

from typing import NamedTuple

import ml_collections

from plate_jax.models.ddn import DDN
from plate_jax.models.encoders import EncoderConfig
from plate_jax.models.plate import PlanningTransformer

KINDS = ("plate", "ddn")


class Trained(NamedTuple):
    """A trained planner: the module, its variables ({"params": ...}) and the checkpoint step they come from."""

    model: PlanningTransformer | DDN
    variables: dict
    step: int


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
