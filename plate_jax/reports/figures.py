"""Figures for a workdir (matplotlib: the optional `viz` extra): training curves and planned-vs-true steps."""

from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np

from plate_jax.data.pipeline import PlanningSet
from plate_jax.envs import closed_loop, render
from plate_jax.reports import checkpoint_suffix


def _figures_dir(workdir: Path) -> Path | None:
    """WORKDIR/figures, or None (and how to get matplotlib) without it."""
    try:
        import matplotlib

        matplotlib.use("Agg")
    except ImportError:
        print("figures skipped: matplotlib is not installed (pip install 'plate-jax[viz]')")
        return None
    out = workdir / "figures"
    out.mkdir(exist_ok=True)
    return out


def write_all(
    workdir: Path, test: PlanningSet, plans_NxT: np.ndarray, planner: str, num_examples: int, checkpoint: str | int
) -> list[Path]:
    """WORKDIR/figures/{training_curves,plans}.png (plans named by checkpoint_suffix; the curves where WORKDIR holds
    the training run), their paths printed; without matplotlib, says how to get it and writes nothing."""
    out = _figures_dir(workdir)
    if out is None:
        return []
    paths = _training_curves(workdir, out)
    name = f"plans{checkpoint_suffix(checkpoint)}.png"
    paths.append(plans_figure(test, plans_NxT, planner, num_examples, out / name))
    return _printed(paths)


def write_reaching(
    workdir: Path, episodes, appearances, positions_ExNx3, size: int, num_examples: int, checkpoint: str | int
) -> list[Path]:
    """WORKDIR/figures/{training_curves,episodes}.png for the reaching benchmark (matplotlib and names as
    write_all)."""
    out = _figures_dir(workdir)
    if out is None:
        return []
    paths = _training_curves(workdir, out)
    name = f"episodes{checkpoint_suffix(checkpoint)}.png"
    paths.append(episodes_figure(episodes, appearances, positions_ExNx3, size, num_examples, out / name))
    return _printed(paths)


def _training_curves(workdir: Path, out: Path) -> list[Path]:
    """OUT/training_curves.png when workdir holds a training run (metrics.jsonl), else nothing."""
    metrics_path = workdir / "metrics.jsonl"
    return [training_curves(metrics_path, out / "training_curves.png")] if metrics_path.exists() else []


def _printed(paths: list[Path]) -> list[Path]:
    print("figures: " + ", ".join(str(path) for path in paths))
    return paths


def episodes_figure(episodes, appearances, positions_ExNx3, size: int, num_examples: int, out: Path) -> Path:
    """Start and goal images of a few episodes, the executed fingertip path drawn over the start image."""
    import matplotlib.pyplot as plt

    picks = np.arange(min(num_examples, len(episodes.start)))
    pick = lambda tree: jax.tree.map(lambda x: x[picks], tree)  # noqa: E731
    starts, goals = closed_loop.episode_images(pick(episodes), pick(appearances), jax.random.key(0), size)
    fig, axes = plt.subplots(2, len(picks), figsize=(2.4 * len(picks), 5), squeeze=False)
    for column, i in enumerate(picks):
        appearance = jax.tree.map(lambda x, i=i: x[i], appearances)
        pixels = np.asarray(jax.vmap(lambda p, a=appearance: render.project(a, p, size))(positions_ExNx3[i]))
        axes[0, column].imshow(np.asarray(starts[column]))
        axes[0, column].plot(pixels[:, 1], pixels[:, 0], "-o", color="white", markersize=2, linewidth=1)
        axes[1, column].imshow(np.asarray(goals[column]))
        axes[0, column].set_title(f"episode {i}: start", fontsize=8)
        axes[1, column].set_title("goal", fontsize=8)
    for ax in axes.ravel():
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def training_curves(metrics_path: Path, out: Path) -> Path:
    """Training loss and validation SR / mIoU against the step, from metrics.jsonl."""
    import matplotlib.pyplot as plt

    records = [json.loads(line) for line in metrics_path.read_text().splitlines()]
    train = [r for r in records if r["split"] == "train"]
    val = [r for r in records if r["split"] == "val"]
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.5))
    for key, label in (("loss", "total"), ("cross_entropy", "action cross-entropy"), ("state_error", "state error")):
        left.plot([r["step"] for r in train], [r[key] for r in train], label=label)
    left.set(xlabel="step", ylabel="training loss (per sample)", title="training")
    left.legend()
    for key, label in (("sr", "SR"), ("accuracy", "accuracy"), ("miou", "mIoU (per sample)")):
        right.plot([r["step"] for r in val], [100 * r[key] for r in val], marker="o", label=label)
    right.set(xlabel="step", ylabel="%", title="validation, greedy planning")
    right.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def plans_figure(test: PlanningSet, plans_NxT: np.ndarray, planner: str, num_examples: int, out: Path) -> Path:
    """As the paper's Fig. 3: for test samples spread over the split, the true and the planned step names side by
    side, planned steps green where right and red where wrong."""
    import matplotlib.pyplot as plt

    picks = np.linspace(0, len(test) - 1, num_examples).round().astype(int)
    horizon = test.horizon
    fig, ax = plt.subplots(figsize=(3.2 * horizon + 2, 1.2 * num_examples + 0.6))
    ax.set(xlim=(0, horizon + 1), ylim=(0, 2 * num_examples), title=f"test samples: true (top) and {planner}")
    ax.axis("off")
    for t in range(horizon):
        ax.text(t + 1, 2 * num_examples, f"step {t + 1}", fontsize=8, weight="bold", va="top")
    for row, i in enumerate(picks):
        y = 2 * (num_examples - row) - 1.0
        ax.text(0, y, f"{test.task_names[test.task[i]]}\n({test.video_names[test.video[i]]})", fontsize=7, va="center")
        for t in range(horizon):
            true, planned = test.actions[i, t], plans_NxT[i, t]
            ax.text(t + 1, y + 0.35, test.action_names[true], fontsize=7, va="center")
            colour = "tab:green" if true == planned else "tab:red"
            ax.text(t + 1, y - 0.35, test.action_names[planned], fontsize=7, va="center", color=colour)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def write_reliability(workdir: Path, plan_probabilities: dict, checkpoint: str | int) -> Path | None:
    """WORKDIR/figures/reliability.png (named by checkpoint_suffix): the best beam's accuracy against its
    confidence, by bin, for its model probability, its calibrated probability among the beams and (where the
    predictions hold it) its Platt-scaled share of the beams."""
    out = _figures_dir(workdir)
    if out is None:
        return None
    import matplotlib.pyplot as plt

    keys = [key for key in ("model", "calibrated", "platt") if f"reliability_{key}" in plan_probabilities]
    fig, axes = plt.subplots(1, len(keys), figsize=(4 * len(keys), 3.8))
    for ax, key in zip(axes, keys, strict=True):
        bins = plan_probabilities[f"reliability_{key}"]
        count, confidence, accuracy = (np.asarray(bins[k], float) for k in ("count", "confidence", "accuracy"))
        edges = np.linspace(0, 1, len(count) + 1)
        full = count > 0
        ax.bar(edges[:-1][full], accuracy[full], width=1 / len(count), align="edge", alpha=0.6, label="accuracy")
        ax.plot(confidence[full], accuracy[full], "o", color="black", markersize=3, label="bin mean confidence")
        ax.plot([0, 1], [0, 1], "--", color="grey", linewidth=1)
        ece = plan_probabilities[f"ece_{key}"]
        ax.set(xlim=(0, 1), ylim=(0, 1), xlabel="confidence of the best beam", ylabel="share right",
               title=f"{key} (ECE {100 * ece:.1f} %)")  # fmt: skip
        ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    path = out / f"reliability{checkpoint_suffix(checkpoint)}.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return _printed([path])[0]
