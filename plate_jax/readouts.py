"""Read-outs of the T actions from (o_1, o_g) alone, with no sequence model: closed-form ridge regression and a
per-position MLP classifier, both on standardised endpoint features (images area-averaged to IMAGE_SIDE pixels a
side first). They are the bar for any planner that learns from the same observations: one that falls below them
learns less than its inputs hold."""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from plate_jax import metrics
from plate_jax.data.pipeline import PlanningSet, epoch_order

IMAGE_SIDE = 16  # images are area-averaged to IMAGE_SIDE x IMAGE_SIDE before they are read out


@struct.dataclass
class Readout:
    """A fitted read-out (a pytree: jit and closed_loop take it as a traced argument): features standardised with
    the training windows' mean and scale [I], then scored. kind "ridge": params {"kernel": [I, T*V], "bias": [T*V]};
    kind "mlp": ReadoutMLP's variables."""

    mean_I: np.ndarray
    scale_I: np.ndarray
    params: dict
    kind: str = struct.field(pytree_node=False)
    horizon: int = struct.field(pytree_node=False)
    num_actions: int = struct.field(pytree_node=False)
    hidden: int = struct.field(pytree_node=False, default=0)  # mlp: the hidden width

    def scores(self, obs_start, obs_goal) -> jax.Array:
        """[B, T, V] scores of every action at every position, from o_1 and o_g [B, *obs_shape]."""
        x_BxI = (endpoint_features(obs_start, obs_goal) - self.mean_I) / self.scale_I
        if self.kind == "ridge":
            scores = x_BxI @ self.params["kernel"] + self.params["bias"]
        else:
            scores = ReadoutMLP(self.hidden, self.horizon * self.num_actions).apply(self.params, x_BxI)
        return scores.reshape(len(x_BxI), self.horizon, self.num_actions)

    def plans(self, windows: PlanningSet, batch_size: int = 1024) -> np.ndarray:
        """The best action at every position [N, T] for every window."""
        return np.concatenate([
            np.asarray(self.scores(windows.obs[i : i + batch_size, 0], windows.obs[i : i + batch_size, -1]).argmax(-1))
            for i in range(0, len(windows), batch_size)
        ])  # fmt: skip


class ReadoutMLP(nn.Module):
    """One hidden ReLU layer with dropout, then a score for every (position, action)."""

    hidden: int
    outputs: int
    dropout: float = 0.0

    @nn.compact
    def __call__(self, x_BxI, deterministic: bool = True):
        h = nn.relu(nn.Dense(self.hidden)(x_BxI))
        return nn.Dense(self.outputs)(nn.Dropout(self.dropout)(h, deterministic=deterministic))


def endpoint_features(obs_start, obs_goal) -> jax.Array:
    """concat(o_1, o_g) flattened, float32 [B, I]: feature vectors as they are; uint8 images [B, Y, X, C] in [0, 1],
    area-averaged to IMAGE_SIDE x IMAGE_SIDE (Y and X must be multiples of it)."""

    def one(obs):
        obs = jnp.asarray(obs)
        if obs.ndim == 4:
            b, y, x, c = obs.shape
            obs = obs.astype(jnp.float32).reshape(b, IMAGE_SIDE, y // IMAGE_SIDE, IMAGE_SIDE, x // IMAGE_SIDE, c)
            obs = obs.mean((2, 4)) / 255.0
        return obs.reshape(len(obs), -1).astype(jnp.float32)

    return jnp.concatenate([one(obs_start), one(obs_goal)], -1)


def _standardised(train: PlanningSet) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x = np.asarray(endpoint_features(train.obs[:, 0], train.obs[:, -1]), np.float64)
    mean, scale = x.mean(0), x.std(0) + 1e-6
    return (x - mean) / scale, mean.astype(np.float32), scale.astype(np.float32)


def _sr(readout: Readout, windows: PlanningSet) -> float:
    return float((readout.plans(windows) == windows.actions).all(1).mean())


def ridge_fits(x_NxI: np.ndarray, y_NxO: np.ndarray, alphas):
    """(alpha, kernel [I, O], bias [O]) of the closed-form ridge regression of y on standardised x for each penalty
    lambda = alpha * N (the features have unit variance, so alpha is scale-free)."""
    n = len(x_NxI)
    y_mean = y_NxO.mean(0)
    y_NxO = y_NxO - y_mean
    dual = n < x_NxI.shape[1]  # solve in the smaller of the two spaces
    gram = x_NxI @ x_NxI.T if dual else x_NxI.T @ x_NxI
    rhs = y_NxO if dual else x_NxI.T @ y_NxO
    for alpha in sorted(alphas):
        solution = np.linalg.solve(gram + alpha * n * np.eye(len(gram)), rhs)
        kernel = x_NxI.T @ solution if dual else solution
        yield alpha, kernel.astype(np.float32), y_mean.astype(np.float32)


def fit_ridge(train: PlanningSet, val: PlanningSet, alphas) -> tuple[Readout, float, dict[float, float]]:
    """Ridge regression of the T one-hot actions on the standardised (o_1, o_g), in closed form, for each penalty
    lambda = alpha * N (N training windows). Returns the fit with the best validation SR (ties: the largest alpha),
    its alpha, and the validation SR of every alpha."""
    x_NxI, mean, scale = _standardised(train)
    n, t, v = len(train), train.horizon, train.num_actions
    fits, validation_sr = {}, {}
    for alpha, kernel, bias in ridge_fits(x_NxI, np.eye(v)[train.actions].reshape(n, t * v), alphas):
        fits[alpha] = Readout(mean, scale, {"kernel": kernel, "bias": bias}, "ridge", t, v)
        validation_sr[alpha] = _sr(fits[alpha], val)
    best = max(sorted(validation_sr, reverse=True), key=validation_sr.get)
    return fits[best], best, validation_sr


@struct.dataclass
class TaskClassifier:
    """The task of a window from (o_1, o_g): a ridge read-out of the one-hot task, its scores turned into
    probabilities by a softmax at a temperature fitted on validation (a pytree, as Readout)."""

    readout: Readout
    temperature: float

    def log_probs(self, obs_start, obs_goal) -> jax.Array:
        """[B, C] log p(task | o_1, o_g)."""
        return jax.nn.log_softmax(self.readout.scores(obs_start, obs_goal)[:, 0] / self.temperature)

    def log_probs_of(self, windows: PlanningSet, batch_size: int = 1024) -> np.ndarray:
        """[N, C] for every window."""
        return np.concatenate([
            np.asarray(self.log_probs(windows.obs[i : i + batch_size, 0], windows.obs[i : i + batch_size, -1]))
            for i in range(0, len(windows), batch_size)
        ])  # fmt: skip


def fit_task_classifier(train: PlanningSet, val: PlanningSet, alphas) -> tuple[TaskClassifier, dict]:
    """The task classifier of (o_1, o_g) on the training windows: the penalty with the best validation accuracy
    (ties: the largest), then the softmax temperature with the lowest validation negative log-likelihood. Returns it
    and what was chosen, with the validation accuracy of every penalty."""
    x_NxI, mean, scale = _standardised(train)
    c = len(train.task_names)
    fits, accuracy = {}, {}
    for alpha, kernel, bias in ridge_fits(x_NxI, np.eye(c)[train.task], alphas):
        fits[alpha] = Readout(mean, scale, {"kernel": kernel, "bias": bias}, "ridge", 1, c)
        accuracy[alpha] = float((fits[alpha].plans(val)[:, 0] == val.task).mean())
    alpha = max(sorted(accuracy, reverse=True), key=accuracy.get)
    scores_NxC = TaskClassifier(fits[alpha], 1.0).log_probs_of(val)  # a softmax at t of these is one of the scores at t
    true_N = val.task[:, None]
    nll = {t: -float(jnp.take_along_axis(jax.nn.log_softmax(scores_NxC / t), true_N, 1).mean())
           for t in metrics.TEMPERATURES}  # fmt: skip
    temperature = min(nll, key=nll.get)
    chosen = {"alpha": alpha, "temperature": temperature, "validation_accuracy": [[a, x] for a, x in accuracy.items()]}
    return TaskClassifier(fits[alpha], temperature), chosen


def task_actions(train: PlanningSet) -> np.ndarray:
    """[C, V] bool: the actions that occur in each task's training plans (what task-constrained search allows)."""
    out = np.zeros((len(train.task_names), train.num_actions), bool)
    out[np.repeat(train.task, train.horizon), train.actions.ravel()] = True
    return out


def fit_mlp(
    train: PlanningSet,
    val: PlanningSet,
    *,
    hidden: int = 512,
    dropout: float = 0.5,
    learning_rate: float = 1e-3,
    weight_decay: float = 1e-2,
    batch_size: int = 64,
    max_epochs: int = 100,
    patience: int = 10,
    seed: int = 0,
) -> tuple[Readout, list[float]]:
    """A per-position MLP classifier on the standardised (o_1, o_g), trained with AdamW on the summed cross-entropy
    of the T positions and stopped early: the epoch with the best validation SR, once `patience` epochs brought none
    better. Returns it and the validation SR of every epoch."""
    x_NxI, mean, scale = _standardised(train)
    x_NxI = x_NxI.astype(np.float32)
    t, v = train.horizon, train.num_actions
    model = ReadoutMLP(hidden, t * v, dropout)
    params = model.init(jax.random.key(seed), x_NxI[:1])
    optimiser = optax.adamw(learning_rate, weight_decay=weight_decay)
    opt_state = optimiser.init(params)

    @jax.jit
    def step(params, opt_state, x_BxI, actions_BxT, key):
        def loss(params):
            logits = model.apply(params, x_BxI, deterministic=False, rngs={"dropout": key}).reshape(-1, t, v)
            return optax.softmax_cross_entropy_with_integer_labels(logits, actions_BxT).sum(1).mean()

        grads = jax.grad(loss)(params)
        updates, opt_state = optimiser.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state

    batch_size = min(batch_size, len(train))
    history, best, best_sr, key = [], None, -1.0, jax.random.key(seed + 1)
    for epoch in range(max_epochs):
        order = epoch_order(len(train), seed, epoch)
        for begin in range(0, len(order) - batch_size + 1, batch_size):
            rows = order[begin : begin + batch_size]
            key, dropout_key = jax.random.split(key)
            params, opt_state = step(params, opt_state, x_NxI[rows], train.actions[rows], dropout_key)
        readout = Readout(mean, scale, jax.device_get(params), "mlp", t, v, hidden)
        history.append(_sr(readout, val))
        if history[-1] > best_sr:
            best, best_sr = readout, history[-1]
        elif epoch - int(np.argmax(history)) >= patience:
            break
    return best, history
