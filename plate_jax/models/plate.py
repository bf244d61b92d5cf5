"""PlaTe's networks (paper section III) in flax.linen.

The encoder f (models.encoders) maps (o_t, o_g) to a latent state s_t. PlanningTransformer reads tokens
concat(s_t, onehot(a_{t-1})) (a_0 = zeros, the BOS token; with goal_input also the goal state s_g = f(o_g, o_g))
through a causal pre-LayerNorm transformer and predicts, at each position t, the next state s_hat_{t+1} and the logits
of a_t. Training is teacher-forced over the whole sequence; decoding runs one token at a time with an explicit
key-value cache (a pytree in and out), so planning costs one token per step.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from plate_jax.models.encoders import EncoderConfig, make_encoder

NEG_INF = -1e9  # a large finite number: masked logits stay NaN-free

Cache = list[dict[str, jax.Array]]  # per layer: k, v [B, H, L, Dh]


class SelfAttention(nn.Module):
    """Causal multi-head self-attention; with a cache, the new keys and values are written at `index` first.

    Keys and values are kept heads-first, [B, H, L, Dh], the layout both attention products read, so a decoding
    step never copies the cache into another layout.
    """

    num_heads: int
    dropout: float

    @nn.compact
    def __call__(self, x_BxQxD, index, cache: dict | None, deterministic: bool):
        d_model = x_BxQxD.shape[-1]
        head_dim = d_model // self.num_heads
        qkv = nn.DenseGeneral((3, self.num_heads, head_dim), use_bias=False, name="qkv")(x_BxQxD)  # [B,Q,3,H,Dh]
        q_BxHxQxDh, k_BxHxLxDh, v_BxHxLxDh = (jnp.swapaxes(qkv[:, :, i], 1, 2) for i in range(3))
        if cache is not None:
            k_BxHxLxDh = jax.lax.dynamic_update_slice_in_dim(cache["k"], k_BxHxLxDh, index, axis=2)
            v_BxHxLxDh = jax.lax.dynamic_update_slice_in_dim(cache["v"], v_BxHxLxDh, index, axis=2)
            cache = {"k": k_BxHxLxDh, "v": v_BxHxLxDh}
        query_pos = index + jnp.arange(x_BxQxD.shape[1])
        mask_QxL = jnp.arange(k_BxHxLxDh.shape[2])[None, :] <= query_pos[:, None]
        scale = jnp.sqrt(head_dim).astype(x_BxQxD.dtype)
        logits_BxHxQxL = jnp.einsum("bhqd,bhld->bhql", q_BxHxQxDh, k_BxHxLxDh) / scale
        weights = jax.nn.softmax(jnp.where(mask_QxL, logits_BxHxQxL, NEG_INF), axis=-1)
        weights = nn.Dropout(self.dropout)(weights, deterministic=deterministic)
        out_BxQxHxDh = jnp.einsum("bhql,bhld->bqhd", weights, v_BxHxLxDh)
        return nn.DenseGeneral(d_model, axis=(-2, -1), name="out")(out_BxQxHxDh), cache


class Block(nn.Module):
    """A pre-LayerNorm transformer block: x + attn(LN(x)), then x + MLP(LN(x))."""

    num_heads: int
    mlp_dim: int
    dropout: float

    @nn.compact
    def __call__(self, x_BxQxD, index, cache, deterministic: bool):
        h, cache = SelfAttention(self.num_heads, self.dropout)(nn.LayerNorm()(x_BxQxD), index, cache, deterministic)
        x_BxQxD = x_BxQxD + nn.Dropout(self.dropout)(h, deterministic=deterministic)
        h = nn.Dense(x_BxQxD.shape[-1])(nn.gelu(nn.Dense(self.mlp_dim)(nn.LayerNorm()(x_BxQxD))))
        return x_BxQxD + nn.Dropout(self.dropout)(h, deterministic=deterministic), cache


class PlanningTransformer(nn.Module):
    """PlaTe: encoder f, a causal transformer over (state, previous action) tokens, a state head and an action head."""

    num_actions: int
    max_len: int  # longest token sequence (the horizon T)
    encoder: EncoderConfig = EncoderConfig()
    d_model: int = 128
    num_layers: int = 8
    num_heads: int = 8
    mlp_dim: int = 512
    dropout: float = 0.1
    state_noise: float = 0.0  # training: Gaussian noise of this std on the states s_2.. fed to the transformer
    state_inputs: str = "observed"  # observed: s_2.. = f(o_t, o_g) (the paper's teacher forcing) | predicted: the
    #                                 model's own s_hat_t, as planning feeds them
    goal_input: bool = False  # every token also carries s_g = f(o_g, o_g) (the paper's Fig. 2: the goal state is an
    #                           input to both the action and the state model), not only through s_t = f(o_t, o_g)
    state_sees_action: bool = False  # the state head also reads a_t (the paper's g(s_{t+1} | s_t, a_t, s_g)): an MLP
    #                                  of position t's output and an embedding of a_t; else Dense of the output alone

    def setup(self):
        if self.state_inputs not in ("observed", "predicted"):
            raise ValueError(f"config.model.plate.state_inputs: observed or predicted, not {self.state_inputs!r}")
        if self.d_model % self.num_heads:
            raise ValueError(
                f"config.model.plate.d_model={self.d_model} must be divisible by num_heads={self.num_heads}"
            )
        self.state_encoder = make_encoder(self.encoder)
        self.token_proj = nn.Dense(self.d_model)
        self.pos_embed = self.param("pos_embed", nn.initializers.normal(0.02), (self.max_len, self.d_model))
        self.blocks = [Block(self.num_heads, self.mlp_dim, self.dropout) for _ in range(self.num_layers)]
        self.final_norm = nn.LayerNorm()
        if self.state_sees_action:
            self.state_hidden = nn.Dense(self.d_model)
            self.action_embed = nn.Embed(self.num_actions, self.d_model)
        self.state_head = nn.Dense(self.state_dim)
        self.action_head = nn.Dense(self.num_actions)

    @property
    def state_dim(self) -> int:
        return self.encoder.state_dim

    def __call__(
        self,
        obs_BxNxO: jax.Array,
        actions_BxT: jax.Array,
        *,
        deterministic: bool = True,
        hidden_actions_BxT: jax.Array | None = None,
    ):
        """Teacher-forced pass: states s_1..s_{T+1} = f(o_t, o_g), predicted next states [B, T, S], logits [B, T, V].
        hidden_actions_BxT (bool, training): the previous actions fed to these positions are hidden, given as the
        zero vector that BOS is, so that the next action is read from the states, not only from the last action."""
        states_BxNxS = self.encode(obs_BxNxO, obs_BxNxO[:, -1])
        bos_Bx1 = jnp.full_like(actions_BxT[:, :1], -1)
        prev_BxT = jnp.concatenate([bos_Bx1, actions_BxT[:, :-1]], 1)
        if hidden_actions_BxT is not None:
            prev_BxT = jnp.where(hidden_actions_BxT, -1, prev_BxT)
        inputs_BxTxS = states_BxNxS[:, :-1]
        if self.state_noise and not deterministic:  # s_2.. are predicted when planning, never exact: s_1 is exact
            noise_BxTxS = jax.random.normal(self.make_rng("dropout"), inputs_BxTxS.shape).at[:, 0].set(0.0)
            inputs_BxTxS = inputs_BxTxS + self.state_noise * noise_BxTxS
        goal_BxS = states_BxNxS[:, -1]  # f(o_{T+1}, o_g) = f(o_g, o_g)
        hidden_BxTxD, logits_BxTxV, _ = self.step(inputs_BxTxS, prev_BxT, goal_BxS, deterministic=deterministic)
        next_BxTxS = self.next_state(hidden_BxTxD, actions_BxT)
        if self.state_inputs == "predicted":  # T - 1 more passes: position t then sees s_1, s_hat_2.., s_hat_t
            predicted_BxTxS = next_BxTxS
            for _ in range(actions_BxT.shape[1] - 1):
                inputs_BxTxS = jnp.concatenate([states_BxNxS[:, :1], predicted_BxTxS[:, :-1]], 1)
                hidden_BxTxD, logits_BxTxV, _ = self.step(inputs_BxTxS, prev_BxT, goal_BxS, deterministic=deterministic)
                predicted_BxTxS = self.next_state(hidden_BxTxD, actions_BxT)
        return states_BxNxS, next_BxTxS, logits_BxTxV

    def encode(self, obs_BxNxO: jax.Array, goal_BxO: jax.Array) -> jax.Array:
        """s_t = f(o_t, o_g) for every t: [B, N, S]."""
        return self.state_encoder(obs_BxNxO, goal_BxO)

    def step(
        self, states_BxQxS, prev_actions_BxQ, goal_BxS, *, index=0, cache: Cache | None = None, deterministic=True
    ):
        """Tokens at positions index..index+Q-1 (prev action -1 is BOS; the goal state enters them with goal_input):
        the outputs [B, Q, D] (next_state reads them), action logits, updated cache."""
        onehot_BxQxV = jax.nn.one_hot(prev_actions_BxQ, self.num_actions)  # -1 -> the zero vector
        parts = [states_BxQxS, onehot_BxQxV]
        if self.goal_input:
            parts.append(jnp.broadcast_to(goal_BxS[:, None], states_BxQxS.shape))
        x = self.token_proj(jnp.concatenate(parts, -1))
        x = x + jax.lax.dynamic_slice_in_dim(self.pos_embed, index, x.shape[1])[None]
        new_cache = []
        for layer, block in enumerate(self.blocks):
            x, layer_cache = block(x, index, None if cache is None else cache[layer], deterministic)
            new_cache.append(layer_cache)
        x = self.final_norm(x)
        return x, self.action_head(x), (None if cache is None else new_cache)

    def next_state(self, hidden: jax.Array, actions: jax.Array | None) -> jax.Array:
        """s_hat_{t+1} [..., S] from position t's output [..., D] and, with state_sees_action, the action a_t taken
        there [...] (the two broadcast)."""
        if not self.state_sees_action:
            return self.state_head(hidden)
        return self.state_head(nn.gelu(self.state_hidden(hidden) + self.action_embed(actions)))

    def plan_start(self, obs_O, goal_O, num_beams: int, horizon: int):
        """The planning interface (planning.py): s_1 = f(o_1, o_g), and the carry per beam: an empty cache of
        `horizon` tokens and the goal state s_g = f(o_g, o_g)."""
        if horizon > self.max_len:
            raise ValueError(f"horizon {horizon} exceeds the model's max_len {self.max_len} (the trained T)")
        start_S, goal_S = self.encode(jnp.stack([obs_O, goal_O])[None], goal_O[None])[0]
        return start_S, (init_cache(self, num_beams, horizon), jnp.broadcast_to(goal_S, (num_beams, len(goal_S))))

    def plan_step(self, states_KxS, prev_actions_K, index, carry: tuple[Cache, jax.Array]):
        """One token per beam: the action logits and s_hat_{t+1} after each action (with state_sees_action; else the
        same whichever action is taken)."""
        cache, goal_KxS = carry
        hidden_Kx1xD, logits_Kx1xV, cache = self.step(
            states_KxS[:, None], prev_actions_K[:, None], goal_KxS, index=index, cache=cache
        )
        every_action_1xV = jnp.arange(self.num_actions)[None]  # [K, 1, D] and [1, V] broadcast to [K, V]
        next_KxVxS = jnp.broadcast_to(
            self.next_state(hidden_Kx1xD, every_action_1xV), (len(states_KxS), self.num_actions, self.state_dim)
        )
        return logits_Kx1xV[:, 0], next_KxVxS, (cache, goal_KxS)


def init_cache(model: PlanningTransformer, batch_size: int, length: int | None = None) -> Cache:
    """An empty key-value cache for `batch_size` sequences of up to `length` (default max_len) tokens (zeros, never
    jnp.empty)."""
    shape = (batch_size, model.num_heads, length or model.max_len, model.d_model // model.num_heads)
    return [{"k": jnp.zeros(shape), "v": jnp.zeros(shape)} for _ in range(model.num_layers)]


def count_params(params) -> int:
    return sum(x.size for x in jax.tree.leaves(params))
