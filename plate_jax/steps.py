"""The pure, jittable parts of training: TrainState, the optimiser, train_step (pmap-ready), eval_step, and their
forms for several seeds (train.num_seeds = S > 1: S independent seeds stacked on a leading seed axis, seed s being
the run that config.seed + s would give alone). One seed has no seed axis: its state, checkpoints and compiled step
are those of a single run.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np
import optax
from flax import struct
from flax.training import train_state

from plate_jax.augment import augment_features, augment_windows
from plate_jax.data.pipeline import Batch
from plate_jax.losses import plate_loss
from plate_jax.models.encoders import WHITENING, fit_whitening
from plate_jax.models.plate import PlanningTransformer

Metrics = dict[str, jax.Array]


@dataclasses.dataclass(frozen=True)
class LossWeights:
    state_weight: float = 1.0
    action_weight: float = 1.0
    state_target_gradient: bool = True
    label_smoothing: float = 0.0


@dataclasses.dataclass(frozen=True)
class Augmentation:
    """Training windows (plate_jax.augment). Images: a shift of up to `shift` pixels, with `tone` random tone curves,
    with `shadow` a darkened half-plane, with `colour` a colour change. Features: Gaussian `noise` (relative to each
    observation's scale) and feature `dropout`. Plans: each previous action fed to the transformer hidden with
    probability `action_dropout` (PlanningTransformer only)."""

    shift: int = 0
    colour: bool = False
    tone: bool = False
    shadow: bool = False
    noise: float = 0.0
    dropout: float = 0.0
    action_dropout: float = 0.0

    @classmethod
    def from_config(cls, train) -> Augmentation:
        """The augmentation config.train (`train`) asks for."""
        return cls(
            shift=train.augment_shift, colour=train.augment_colour, tone=train.augment_tone,
            shadow=train.augment_shadow, noise=train.feature_noise, dropout=train.feature_dropout,
            action_dropout=train.action_dropout,
        )  # fmt: skip

    def images(self) -> bool:
        """Whether any image augmentation is on."""
        return bool(self.shift or self.colour or self.tone or self.shadow)

    def windows(self, obs_BxNxYxXxC: jax.Array, key: jax.Array) -> jax.Array:
        """Image windows augmented (augment_windows) by this augmentation's image fields."""
        return augment_windows(
            obs_BxNxYxXxC, key, shift=self.shift, colour=self.colour, tone=self.tone, shadow=self.shadow
        )


class TrainState(train_state.TrainState):
    """Flax's train state, with the loss weights, the augmentation and, with train.ema_decay, `ema_params`: the
    parameters' exponential moving average, which validation, evaluation and load_planner plan with."""

    loss: LossWeights = struct.field(pytree_node=False, default=LossWeights())
    augmentation: Augmentation = struct.field(pytree_node=False, default=Augmentation())
    ema_decay: float = struct.field(pytree_node=False, default=0.0)
    ema_params: Any = None

    @property
    def planning_params(self):
        """The parameters planning uses: the moving average with train.ema_decay, else the trained ones."""
        return self.params if self.ema_params is None else self.ema_params


def average_params(state: TrainState) -> TrainState:
    """The moving average after a step: decay min(ema_decay, (1 + step) / (10 + step)), so the early average is not
    held at the initialisation; a parameter that did not move keeps its exact value."""
    if state.ema_params is None:
        return state
    decay = jnp.minimum(state.ema_decay, (1.0 + state.step) / (10.0 + state.step))
    ema = jax.tree.map(lambda e, p: e + (1.0 - decay) * (p - e), state.ema_params, state.params)
    return state.replace(ema_params=ema)


def seed_keys(config: ml_collections.ConfigDict) -> tuple[jax.Array, jax.Array]:
    """The initialisation and dropout keys of each seed, [S] each (one key each for one seed): seed s's are those
    of config.seed + s alone."""
    if config.train.num_seeds < 1:
        raise ValueError(f"config.train.num_seeds must be >= 1, got {config.train.num_seeds}")
    keys = [jax.random.split(jax.random.key(config.seed + s)) for s in range(config.train.num_seeds)]
    if len(keys) == 1:
        return keys[0][0], keys[0][1]
    return jnp.stack([k[0] for k in keys]), jnp.stack([k[1] for k in keys])


def create_train_states(
    config, model, obs_shape, obs_dtype, total_steps: int = 1, train_obs: np.ndarray | None = None
) -> TrainState:
    """A fresh train state per seed, stacked on a leading seed axis [S, ...] (one state for one seed). With
    config.model.encoder.whiten, the encoder's whitening is fit on `train_obs` [N, T+1, O], the training windows'
    observations (when restoring into it, the checkpoint's values replace it: any train_obs, or none, will do)."""
    init_keys, _ = seed_keys(config)
    if init_keys.ndim == 0:
        states = create_train_state(config, model, obs_shape, obs_dtype, init_keys, total_steps)
    else:
        states = jax.vmap(lambda k: create_train_state(config, model, obs_shape, obs_dtype, k, total_steps))(init_keys)
    if config.model.encoder.whiten and train_obs is not None:
        k = min(config.model.encoder.whiten, train_obs.shape[-1])  # as the encoder caps it
        fitted = fit_whitening(train_obs.reshape(-1, train_obs.shape[-1]), k)

        def fit(path, x):
            return jnp.broadcast_to(fitted[path[-1].key], x.shape) if path[-1].key in WHITENING else x

        states = states.replace(params=jax.tree_util.tree_map_with_path(fit, states.params))
        if states.ema_params is not None:
            states = states.replace(ema_params=jax.tree.map(jnp.copy, states.params))
    return states


def seed_slice(tree, s: int):
    """Seed s of a tree with a leading seed axis (a train state, its parameters, metric sums)."""
    return jax.tree.map(lambda x: x[s], tree)


def unstack(states: TrainState) -> list[TrainState]:
    """The train state of each seed."""
    if np.ndim(states.step) == 0:  # a restored single state's step may be a Python int
        return [states]
    return [seed_slice(states, s) for s in range(len(states.step))]


def first_step(states: TrainState) -> int:
    """The step of train states (every seed is at the same one)."""
    return int(np.ravel(states.step)[0])


def make_optimizer(train: ml_collections.ConfigDict, total_steps: int) -> optax.GradientTransformation:
    """The optimiser config.train describes. total_steps (of the whole run) shapes a cosine schedule's values, never
    the optimiser state's structure, so a state to restore into may be built with any."""
    learning_rate = train.learning_rate
    if train.schedule == "cosine":
        warmup = min(train.warmup_epochs * total_steps // max(train.num_epochs, 1), total_steps - 1)
        learning_rate = optax.warmup_cosine_decay_schedule(0.0, train.learning_rate, warmup, max(total_steps, 1))
    elif train.schedule != "constant":
        raise ValueError(f"config.train.schedule must be 'constant' or 'cosine', got {train.schedule!r}")
    if train.optimizer == "adam":
        return optax.adam(learning_rate)
    if train.optimizer == "adamw":  # kernels only: biases, per-feature scales (1-d) and the whitening are not decayed
        decayed = lambda params: jax.tree_util.tree_map_with_path(  # noqa: E731
            lambda path, x: x.ndim > 1 and path[-1].key not in WHITENING, params
        )
        return optax.adamw(learning_rate, weight_decay=train.weight_decay, mask=decayed)
    raise ValueError(f"config.train.optimizer must be 'adam' or 'adamw', got {train.optimizer!r}")


def create_train_state(config, model, obs_shape, obs_dtype, rng: jax.Array, total_steps: int = 1) -> TrainState:
    """A fresh train state of `model` (a planner of plate_jax.models) for observations of this shape and dtype;
    total_steps: of the whole run, for the learning-rate schedule (make_optimizer)."""
    horizon = config.data.horizon
    t = config.train
    augmentation = Augmentation.from_config(t)
    if augmentation.images() and len(obs_shape) != 3:
        raise ValueError(
            "train.augment_shift / augment_colour / augment_tone / augment_shadow apply to image observations "
            f"[height, width, channels]; these are {obs_shape}"
        )
    if not 0 <= augmentation.action_dropout < 1:
        raise ValueError(f"config.train.action_dropout must lie in [0, 1), got {augmentation.action_dropout}")
    if augmentation.action_dropout and not isinstance(model, PlanningTransformer):
        raise ValueError("config.train.action_dropout applies to PlaTe (model.kind plate), whose inputs hold actions")
    if (augmentation.noise or augmentation.dropout) and len(obs_shape) != 1:
        raise ValueError(f"train.feature_noise / train.feature_dropout apply to feature vectors; these are {obs_shape}")
    obs = jnp.zeros((1, horizon + 1, *obs_shape), obs_dtype)
    params = model.init(rng, obs, jnp.zeros((1, horizon), jnp.int32))["params"]
    return TrainState.create(
        apply_fn=model.apply,
        params=params,
        tx=make_optimizer(config.train, total_steps),
        loss=LossWeights(**config.loss),
        augmentation=augmentation,
        ema_decay=t.ema_decay,
        # a copy: a jitted step that donates the state (as training's does) may not be given one buffer twice
        ema_params=jax.tree.map(jnp.copy, params) if t.ema_decay else None,
    )


def _loss_terms(state: TrainState, params, batch: Batch, rngs, deterministic: bool, **inputs):
    states, next_states, logits = state.apply_fn(
        {"params": params}, batch["obs"], batch["actions"], deterministic=deterministic, rngs=rngs, **inputs
    )
    return plate_loss(states, next_states, logits, batch["actions"], **dataclasses.asdict(state.loss))


def _sums(terms: dict[str, jax.Array]) -> Metrics:
    """Per-sample terms summed over the batch, plus the sample count: normalised on the host."""
    sums = {key: value.sum() for key, value in terms.items()}
    sums["count"] = jnp.asarray(terms["loss"].shape[0], jnp.float32)
    return sums


def train_step(
    state: TrainState, batch: Batch, rng: jax.Array, *, axis_name: str | None = None
) -> tuple[TrainState, Metrics]:
    """One optimiser step on a batch, then the moving average's update (average_params). With `axis_name`, gradients
    are averaged and metric sums added across that axis."""
    rng = jax.random.fold_in(rng, state.step)
    if axis_name is not None:
        rng = jax.random.fold_in(rng, jax.lax.axis_index(axis_name))
    a = state.augmentation
    if a.images():
        batch = {**batch, "obs": a.windows(batch["obs"], jax.random.fold_in(rng, 1))}
    if a.noise or a.dropout:
        obs = augment_features(batch["obs"], jax.random.fold_in(rng, 2), noise=a.noise, dropout=a.dropout)
        batch = {**batch, "obs": obs}
    inputs = {}
    if a.action_dropout:
        inputs["hidden_actions_BxT"] = jax.random.bernoulli(
            jax.random.fold_in(rng, 3), a.action_dropout, batch["actions"].shape
        )
    grad_fn = jax.value_and_grad(
        lambda p: _loss_terms(state, p, batch, {"dropout": rng}, False, **inputs), has_aux=True
    )
    (_, terms), grads = grad_fn(state.params)
    sums = _sums(terms)
    if axis_name is not None:
        grads = jax.lax.pmean(grads, axis_name)
        sums = jax.lax.psum(sums, axis_name)
    return average_params(state.apply_gradients(grads=grads)), sums


@jax.jit
def eval_step(state: TrainState, batch: Batch) -> Metrics:
    """Teacher-forced loss terms of the planning parameters without dropout, as sums plus a count."""
    _, terms = _loss_terms(state, state.planning_params, batch, {}, True)
    return _sums(terms)


def seeds_step(states: TrainState, batch: Batch, rngs: jax.Array, chunk: int = 0) -> tuple[TrainState, Metrics]:
    """train_step for every seed: vmapped over the leading seed axis of the states, the batch and the rngs [S]; for
    one seed (a single key, no seed axis) train_step itself. chunk = k (train.seed_chunk) vmaps k seeds at a time,
    the chunks one after another in the same step (unrolled: as a lax.map loop, the conv encoder's five-seed step did
    not finish its compile and three calls in 10 minutes on XLA's CPU backend, against about 5 s a call unrolled)."""
    if rngs.ndim == 0:
        return train_step(states, batch, rngs)
    if not chunk or chunk >= len(rngs):
        return jax.vmap(train_step)(states, batch, rngs)
    chunks = [jax.tree.map(lambda x, i=i: x[i : i + chunk], (states, batch, rngs)) for i in range(0, len(rngs), chunk)]
    return jax.tree.map(lambda *parts: jnp.concatenate(parts), *[jax.vmap(train_step)(*part) for part in chunks])
