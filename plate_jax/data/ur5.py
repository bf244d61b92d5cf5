"""The UR5 reaching data (the paper's Table II) as PlanningSets: rendered expert demonstrations and evaluation
episodes from the simulator in plate_jax.envs.

train and val: windows of T consecutive steps of seeded expert demonstrations (the paper: 100 demonstrations, 2,150
image-action pairs), training appearances. test: seeded evaluation episodes, a start and the T noise-free moves to the
block, rendered with training appearances. The planners are judged on the same episodes in closed loop, under
training and held-out appearances (envs/closed_loop.py, evaluation.py). Validation also has episodes of its own, drawn
apart from the test's, on which training can judge greedy plans in closed loop (train.select_on =
"open_loop_success").
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from plate_jax import distributed
from plate_jax.data.pipeline import LoadReport, PlanningSet
from plate_jax.envs import reacher, render

RENDER_BATCH = 64  # frames per vmapped render call


@dataclasses.dataclass(frozen=True)
class UR5Config:
    num_demos: int = 100  # training demonstrations (paper: 100)
    num_val_demos: int = 10  # more, for model selection
    num_val_episodes: int = 100  # closed-loop validation episodes (seeded apart from the test's), for model selection
    num_test_episodes: int = 50  # evaluation episodes (paper: 50)
    image_size: int = 128  # pixels per side
    num_distractors: int = 3  # cubes on the floor
    seed: int = 0  # demonstrations, episodes and appearances


def render_frames(tips_Bx3, blocks_Bx3, appearances: render.Appearance, key, size: int) -> np.ndarray:
    """uint8 [B, size, size, 3], rendered in batches of RENDER_BATCH (one compiled shape) over this process's
    devices."""
    scenes = (tips_Bx3, blocks_Bx3, appearances, jax.random.key_data(jax.random.split(key, len(tips_Bx3))))
    return distributed.sharded_map(
        lambda _, batch: _render_batch(*batch, size=size), None, scenes, batch_size=RENDER_BATCH
    )


@functools.partial(jax.jit, static_argnames="size")
def _render_batch(tips_Bx3, blocks_Bx3, appearances, key_data, *, size: int):
    return render.render_many(tips_Bx3, blocks_Bx3, appearances, jax.random.wrap_key_data(key_data), size)


def _appearances(key, count: int, *, held_out: bool, num_distractors: int) -> render.Appearance:
    keys = jax.random.split(key, count)
    sample = lambda k: render.sample_appearance(k, held_out=held_out, num_distractors=num_distractors)  # noqa: E731
    return jax.tree.map(np.asarray, jax.vmap(sample)(keys))


def _planning_set(obs, actions, video, name: str) -> PlanningSet:
    return PlanningSet(
        obs=obs,
        actions=np.asarray(actions, np.int32),
        task=np.zeros(len(actions), np.int32),
        video=np.asarray(video, np.int32),
        action_names=reacher.ACTIONS,
        task_names=("reach the block",),
        video_names=tuple(f"{name}-{i:03d}" for i in range(int(max(video, default=-1)) + 1)),
    )


def _demonstrations(config: UR5Config, env: reacher.ReacherConfig, key, num_demos: int):
    """The seeded expert demonstrations (numpy), their appearances and the key of their render noise."""
    demo_key, appearance_key, noise_key = jax.random.split(key, 3)
    demos = jax.tree.map(
        np.asarray, jax.vmap(lambda k: reacher.demonstration(env, k))(jax.random.split(demo_key, num_demos))
    )
    appearances = _appearances(appearance_key, num_demos, held_out=False, num_distractors=config.num_distractors)
    return demos, appearances, noise_key


def _window_starts(lengths, horizon: int) -> list[tuple[int, int]]:
    """(demonstration, first step) of every window of `horizon` consecutive expert steps, in the windows' order."""
    return [(d, t) for d, length in enumerate(lengths) for t in range(length - horizon + 1)]


def demonstration_windows(
    config: UR5Config, env: reacher.ReacherConfig, horizon: int, key, num_demos: int, name: str
) -> tuple[PlanningSet, int]:
    """Every window of `horizon` consecutive expert steps of `num_demos` demonstrations, and the number of
    image-action pairs they hold."""
    demos, appearances, noise_key = _demonstrations(config, env, key, num_demos)
    demo_of_frame = np.concatenate([np.full(length + 1, d) for d, length in enumerate(demos.length)])
    step_of_frame = np.concatenate([np.arange(length + 1) for length in demos.length])
    frames = render_frames(
        demos.positions[demo_of_frame, step_of_frame],
        demos.block[demo_of_frame],
        jax.tree.map(lambda x: x[demo_of_frame], appearances),
        noise_key,
        config.image_size,
    )
    first_frame = np.concatenate([[0], np.cumsum(demos.length + 1)[:-1]])
    starts = _window_starts(demos.length, horizon)
    obs = [frames[first_frame[d] + t : first_frame[d] + t + horizon + 1] for d, t in starts]
    actions = [demos.actions[d, t : t + horizon] for d, t in starts]
    shape = (0, horizon + 1, config.image_size, config.image_size, 3)
    stacked = np.stack(obs) if obs else np.zeros(shape, np.uint8)
    video = [d for d, _ in starts]
    return _planning_set(stacked, np.reshape(actions, (-1, horizon)), video, name), int(demos.length.sum())


def evaluation_setup(
    config: UR5Config, env: reacher.ReacherConfig, horizon: int, *, held_out: bool = False, split: str = "test"
) -> tuple[reacher.Episode, render.Appearance]:
    """The seeded evaluation episodes of `split` ("test": Table II's; "val": the closed-loop validation episodes,
    drawn apart from them) and their appearances (training or held-out: the same episodes either way)."""
    if split not in ("val", "test"):
        raise ValueError(f"split must be 'val' or 'test', got {split!r}")
    count = config.num_test_episodes if split == "test" else config.num_val_episodes
    root = jax.random.fold_in(jax.random.key(config.seed), 2 if split == "test" else 4)
    episode_key, appearance_key = jax.random.split(root)
    episodes = jax.vmap(lambda k: reacher.episode(env, k, horizon))(jax.random.split(episode_key, count))
    appearances = _appearances(appearance_key, count, held_out=held_out, num_distractors=config.num_distractors)
    return episodes, appearances


def evaluation_windows(config: UR5Config, env: reacher.ReacherConfig, horizon: int) -> PlanningSet:
    """The evaluation episodes offline, training appearances: the frames along each episode's T noise-free moves,
    ending with the goal image (the fingertip at the block)."""
    episodes, appearances = evaluation_setup(config, env, horizon)
    positions = _episode_positions(env, episodes)
    e, size = config.num_test_episodes, config.image_size
    frames = render_frames(
        np.asarray(positions).reshape(-1, 3),
        np.repeat(np.asarray(episodes.block), horizon + 1, 0),
        jax.tree.map(lambda x: np.repeat(x, horizon + 1, 0), appearances),
        jax.random.fold_in(jax.random.key(config.seed), 3),
        size,
    ).reshape(e, horizon + 1, size, size, 3)
    return _planning_set(frames, np.asarray(episodes.moves), np.arange(e), "episode")


def _episode_positions(env: reacher.ReacherConfig, episodes: reacher.Episode) -> jax.Array:
    """[E, T+1, 3]: the fingertip at the start and after each of the episodes' noise-free moves."""
    paths = jax.vmap(lambda start, moves: reacher.path(env, start, moves))(episodes.start, episodes.moves)
    return jnp.concatenate([episodes.start[:, None], paths], 1)


def window_positions(data_config, split: str) -> tuple[np.ndarray, np.ndarray]:
    """The true scene of load()'s `split` windows, in their order, without rendering: the fingertip at each of the
    T + 1 frames [N, T+1, 3] and the block [N, 3] (probes of what the encoder's states hold)."""
    config, env = UR5Config(**data_config.ur5), reacher.ReacherConfig(**data_config.reacher)
    horizon = data_config.horizon
    if split == "test":
        episodes, _ = evaluation_setup(config, env, horizon)
        return np.asarray(_episode_positions(env, episodes)), np.asarray(episodes.block)
    if split not in ("train", "val"):
        raise ValueError(f"split must be 'train', 'val' or 'test', got {split!r}")
    key = jax.random.fold_in(jax.random.key(config.seed), 0 if split == "train" else 1)
    demos, _, _ = _demonstrations(config, env, key, config.num_demos if split == "train" else config.num_val_demos)
    starts = _window_starts(demos.length, horizon)
    tips = np.stack([demos.positions[d, t : t + horizon + 1] for d, t in starts]).reshape(-1, horizon + 1, 3)
    return tips, demos.block[[d for d, _ in starts]].reshape(-1, 3)


def load(data_config) -> tuple[PlanningSet, PlanningSet, PlanningSet, LoadReport, tuple | None]:
    """train / val / test PlanningSets for a `config.data` block with source "ur5", its report, and the closed-loop
    validation episodes with their (training) appearances (None without any)."""
    config, env = UR5Config(**data_config.ur5), reacher.ReacherConfig(**data_config.reacher)
    root = jax.random.key(config.seed)
    train, pairs = demonstration_windows(
        config, env, data_config.horizon, jax.random.fold_in(root, 0), config.num_demos, "demo"
    )
    val, _ = demonstration_windows(
        config, env, data_config.horizon, jax.random.fold_in(root, 1), config.num_val_demos, "val"
    )
    test = evaluation_windows(config, env, data_config.horizon)
    report = LoadReport(kept=[
        f"UR5 reacher: {config.num_demos} demonstrations, {pairs} image-action pairs, {config.image_size}x"
        f"{config.image_size} images",
        f"T={data_config.horizon}: {len(train)} training windows, {len(val)} validation windows "
        f"({config.num_val_demos} demonstrations), {len(test)} test episodes, {config.num_val_episodes} closed-loop "
        "validation episodes",
    ])  # fmt: skip
    episodes = evaluation_setup(config, env, data_config.horizon, split="val") if config.num_val_episodes else None
    return train, val, test, report, episodes
