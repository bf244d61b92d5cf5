"""The analytic FLOP counts (hand counts on small models, XLA's own count of the paper's and the recipe's models), and
the size of the official architecture's config."""

from pathlib import Path

import jax
import jax.numpy as jnp
import pytest

from benchmarks.common import load_config
from plate_jax.flops import plan_flops, sample_flops
from plate_jax.models import EncoderConfig, PlanningTransformer, make_model
from plate_jax.models.plate import count_params

SMALL = PlanningTransformer(
    num_actions=3,
    max_len=2,
    encoder=EncoderConfig(hidden=4, state_dim=2),
    d_model=4,
    num_layers=1,
    num_heads=1,
    mlp_dim=8,
)
RECIPE_SMALL = SMALL.clone(  # the recipe's levers that change the products
    encoder=EncoderConfig(hidden=4, state_dim=2, whiten=3), goal_input=True, state_inputs="predicted"
)
CONFIGS = Path(__file__).parent.parent / "configs"


def test_hand_count_of_a_small_model():
    # O = 5 features, T = 2 actions, N = 3 observations; multiply-adds (x 2 for FLOPs):
    # encoder input  W_o on 3 observations 3 * 5*4 + W_g once 5*4               = 80
    # encoder rest   Dense(4 -> 2) on 3 observations 3 * 4*2                    = 24
    # tokens         2 tokens * (2 + 3)*4                                        = 40
    # block          2 tokens * (qkv 4*12 + out 4*4 + MLP 4*8 + 8*4) = 256; attention 2 * (2 keys * 4) * 2 = 32
    # heads          2 tokens * 4*(2 + 3)                                        = 40
    flops = sample_flops(SMALL, obs_dim=5, horizon=2)
    assert (flops.encoder_input, flops.encoder_rest, flops.transformer) == (160, 48, 2 * (40 + 256 + 32 + 40))
    assert flops.train == 3 * (160 + 48 + 736) - 160
    # planning, K = 3 beams: the encoder once on (o_1, o_g) and (o_g, o_g) (W_o o_1 + W_o o_g + W_g o_g: 3 * 5*4,
    # then 2 * 4*2) and 2 steps * 3 beams of one token (20 + 48 + 16 + 64 + attention over 2 cached keys 2*4*2 + 20)
    assert plan_flops(SMALL, obs_dim=5, horizon=2, beam_size=3) == 2 * (76 + 2 * 3 * 184)


def test_hand_count_with_whitening_goal_states_and_predicted_states():
    # O = 5 whitened onto K = 3 directions, T = 2, N = 3; multiply-adds (x 2 for FLOPs):
    # whitening      (o - mean) @ basis on 3 observations and the goal 4 * 5*3  = 60
    # encoder input  W_o on 3 whitened observations, W_g once 4 * 3*4            = 48
    # encoder rest   Dense(4 -> 2) on 3 observations 3 * 4*2                    = 24
    # per token      projection of concat(state, goal state, action) (2 + 2 + 3)*4 = 28, block 128 + attention 16,
    #                heads 20: 192; 2 tokens, and the transformer runs T = 2 times on predicted states
    flops = sample_flops(RECIPE_SMALL, obs_dim=5, horizon=2)
    assert (flops.whitening, flops.encoder_input, flops.encoder_rest, flops.transformer) == (120, 96, 48, 1536)
    assert flops.train == 3 * 1800 - 96 - 2 * 120  # the data's input gradient and the fixed whitening's none
    # planning, K = 3: whitening 3 * 5*3, first layer 3 * 3*4, rest 2 * 4*2, then 2 steps * 3 beams * 192
    assert plan_flops(RECIPE_SMALL, obs_dim=5, horizon=2, beam_size=3) == 2 * (45 + 36 + 16 + 2 * 3 * 192)


def test_hand_count_with_the_state_head_seeing_actions():
    # SMALL's counts, but the state head is Dense(4 -> 4), the action's embedding added (no product), Dense(4 -> 2):
    # heads per token 4*4 + 4*2 + 4*3 = 36 multiply-adds, not 20; 2 tokens
    flops = sample_flops(SMALL.clone(state_sees_action=True), obs_dim=5, horizon=2)
    assert flops.transformer == 2 * (40 + 256 + 32 + 72)
    # planning, K = 3: per beam and step the state for each of the 3 actions, Dense(4 -> 4) once and Dense(4 -> 2)
    # three times: 20 + 48 + 16 + 64 + 16 + (16 + 3*8 + 12) = 216 multiply-adds
    assert plan_flops(SMALL.clone(state_sees_action=True), obs_dim=5, horizon=2, beam_size=3) == 2 * (76 + 6 * 216)


def model_named(name: str, horizon: int) -> PlanningTransformer:
    """The paper's model, or the recipe's (configs/crosstask_t3.py: whitening, the goal state in every token,
    predicted states), with or without the state head seeing a_t."""
    if name == "paper":
        return PlanningTransformer(num_actions=105, max_len=horizon, dropout=0.0)
    model = make_model(load_config(CONFIGS / "crosstask_t3.py"), num_actions=105)
    assert (model.encoder.whiten, model.goal_input, model.state_inputs) == (128, True, "predicted")
    return model.clone(state_sees_action=name == "recipe, the state head seeing a_t")


@pytest.mark.parametrize(
    "name, horizon", [("paper", 3), ("paper", 4), ("recipe", 3), ("recipe, the state head seeing a_t", 3)]
)
def test_matches_xla_count(name, horizon):
    """XLA counts every operation of the compiled program; the products dominate, so the two agree within 5%."""
    model = model_named(name, horizon)
    obs = jnp.zeros((16, horizon + 1, 3200))
    actions = jnp.zeros((16, horizon), jnp.int32)
    params = model.init(jax.random.key(0), obs, actions)
    forward = jax.jit(model.apply).lower(params, obs, actions).compile().cost_analysis()["flops"]
    ours = sample_flops(model, obs_dim=3200, horizon=horizon)
    assert ours.forward * 16 <= forward <= 1.05 * ours.forward * 16


def test_reference_arch_has_the_official_models_size():
    """configs/reference_arch.py: within 1% of the official code's 101.8 M parameters (PRIOR_ART.md)."""
    config = load_config(CONFIGS / "reference_arch.py")
    model = make_model(config, num_actions=133)
    obs, actions = jnp.zeros((1, 4, 3200)), jnp.zeros((1, 3), jnp.int32)
    params = jax.eval_shape(model.init, jax.random.key(0), obs, actions)
    assert (model.d_model, model.num_heads, model.num_layers, model.state_dim) == (1028, 1, 8, 4)
    assert abs(count_params(params) / 101.8e6 - 1) < 0.01
