"""Planning metrics on predicted and true plans [N, T], with bootstrap intervals, and the table of several planners.

SR: a plan counts only if every step is right. Accuracy: micro, over all N*T steps. mIoU per sample: the set IoU of
each plan's predicted and true actions, averaged (the headline; PDPP's "MIoU2"). mIoU per batch: one set IoU of all
actions in each batch of consecutive samples (PlaTe's table; it grows as the batch shrinks, so its batch size is
part of the number).

Plans of several seeds, [S, N, T], give each sample's metric averaged over the seeds: their mean is the seeds' mean
of SR (or accuracy, mIoU), and the bootstrap resamples samples as for one planner.
"""

from __future__ import annotations

import jax
import numpy as np

METRICS = ("sr", "accuracy", "miou", "miou_batch")


def _check(pred_NxT, gt_NxT) -> tuple[np.ndarray, np.ndarray]:
    """Predicted plans as [S, N, T] (S = 1 for one planner) and true plans [N, T]."""
    pred, gt_NxT = np.asarray(pred_NxT), np.asarray(gt_NxT)
    if pred.shape[-2:] != gt_NxT.shape or gt_NxT.ndim != 2 or pred.ndim not in (2, 3):
        raise ValueError(f"predicted plans {pred.shape} must be [N, T] or [S, N, T], true plans {gt_NxT.shape} [N, T]")
    return pred.reshape(-1, *gt_NxT.shape), gt_NxT


def _set_iou(pred_NxT: np.ndarray, gt_NxT: np.ndarray, group_N: np.ndarray, num_groups: int) -> np.ndarray:
    """Per group: |set(pred) & set(gt)| / |set(pred) | set(gt)| over the rows of that group."""
    num_actions = int(max(pred_NxT.max(), gt_NxT.max())) + 1
    pred_GxV = np.zeros((num_groups, num_actions), bool)
    gt_GxV = np.zeros((num_groups, num_actions), bool)
    pred_GxV[group_N[:, None], pred_NxT] = True
    gt_GxV[group_N[:, None], gt_NxT] = True
    return (pred_GxV & gt_GxV).sum(1) / (pred_GxV | gt_GxV).sum(1)


def per_sample(pred_NxT, gt_NxT) -> dict[str, np.ndarray]:
    """success, step accuracy and set IoU of every sample: [N] each (averaged over seeds); their means are SR,
    accuracy and mIoU."""
    pred_SxNxT, gt_NxT = _check(pred_NxT, gt_NxT)
    correct_SxNxT = pred_SxNxT == gt_NxT
    n = len(gt_NxT)
    return {
        "sr": correct_SxNxT.all(-1).mean(0),
        "accuracy": correct_SxNxT.mean((0, 2)),
        "miou": np.mean([_set_iou(pred, gt_NxT, np.arange(n), n) for pred in pred_SxNxT], 0),
    }


def step_accuracy(pred_NxT, gt_NxT) -> dict[str, object]:
    """Where plans go wrong ([N, T] or [S, N, T] plans, T >= 2, means over seeds): the accuracy of each step
    ("per_step", [T]), and of the last step among the plans whose step before it is right or wrong
    ("last_after_right", "last_after_wrong"; a seed with no such plan is left out, NaN where none has one). A planner
    that reads the last action off the one before it has a far lower accuracy after a wrong one."""
    pred_SxNxT, gt_NxT = _check(pred_NxT, gt_NxT)
    if gt_NxT.shape[1] < 2:
        raise ValueError(f"step_accuracy needs plans of at least 2 steps, got T = {gt_NxT.shape[1]}")
    correct_SxNxT = pred_SxNxT == gt_NxT
    previous_SxN, last_SxN = correct_SxNxT[..., -2], correct_SxNxT[..., -1]

    def mean_where(mask_SxN) -> float:
        values = [last[m].mean() for last, m in zip(last_SxN, mask_SxN, strict=True) if m.any()]
        return float(np.mean(values)) if values else float("nan")

    return {
        "per_step": correct_SxNxT.mean((0, 1)).tolist(),
        "last_after_right": mean_where(previous_SxN),
        "last_after_wrong": mean_where(~previous_SxN),
    }


def _batch_ious(pred_SxNxT: np.ndarray, gt_NxT: np.ndarray, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
    """The set IoU of each batch of `batch_size` consecutive samples (the last may be smaller; averaged over seeds),
    and the batch sizes."""
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    batch_N = np.arange(len(gt_NxT)) // batch_size
    ious = [_set_iou(pred, gt_NxT, batch_N, int(batch_N[-1]) + 1) for pred in pred_SxNxT]
    return np.mean(ious, 0), np.bincount(batch_N)


def miou_per_batch(pred_NxT, gt_NxT, batch_size: int) -> float:
    """The set IoU of each batch of `batch_size` consecutive samples, averaged with the batches weighted by size."""
    ious, sizes = _batch_ious(*_check(pred_NxT, gt_NxT), batch_size)
    return float(np.average(ious, weights=sizes))


def legacy_bitwise_miou(pred_NxT, gt_NxT, batch_size: int | None = None) -> float:
    """P3IV's and SCHEMA's "mIoU" (`acc_iou`, also ViterbiPlanNet's), kept only to compare with their numbers:
    sum(pred & gt) / sum(pred | gt) over a batch of plans, on the integer action ids. The AND and OR are bitwise, not
    a set overlap, so the value depends on how the actions happen to be numbered: a wholly wrong plan [10, 20, 30]
    against [40, 50, 60] scores 52 / 158 = 32.9 %, and [3, 5, 6] against [3, 5, 7] 14 / 15 = 93.3 % where the set IoU
    is 50 %. With `batch_size`, one value per batch of consecutive plans, averaged weighted by size (as their
    evaluation loops average batches); without, one value over all plans."""
    pred_SxNxT, gt_NxT = _check(pred_NxT, gt_NxT)
    if pred_SxNxT.min(initial=0) < 0 or gt_NxT.min(initial=0) < 0:
        raise ValueError("legacy_bitwise_miou takes action ids >= 0")
    batch_N = np.arange(len(gt_NxT)) // (batch_size or len(gt_NxT))
    values = []
    for pred in pred_SxNxT:  # several seeds: their mean
        both_N, either_N = (pred & gt_NxT).sum(1), (pred | gt_NxT).sum(1)
        both_B, either_B = np.bincount(batch_N, both_N), np.bincount(batch_N, either_N)
        ratio_B = np.where(either_B > 0, both_B / np.maximum(either_B, 1), 1.0)  # all-zero plans: theirs gives 1
        values.append(np.average(ratio_B, weights=np.bincount(batch_N)))
    return float(np.mean(values))


def macro_precision(pred_NxT, gt_NxT) -> float:
    """P3IV's "mAcc": the precision of each action id over all N*T steps, TP / (TP + FP), averaged over every id
    that occurs in the predictions or the truth (an id never predicted has precision 0), as scikit-learn's
    precision_score(gt, pred, average="macro", zero_division=0). Not the step accuracy of the other code bases."""
    pred_SxNxT, gt_NxT = _check(pred_NxT, gt_NxT)
    values = []
    for pred in pred_SxNxT:
        p, g = pred.ravel(), gt_NxT.ravel()
        ids = np.union1d(p, g)
        predicted = np.array([(p == i).sum() for i in ids])
        right = np.array([((p == i) & (g == i)).sum() for i in ids])
        values.append(np.mean(np.where(predicted > 0, right / np.maximum(predicted, 1), 0.0)))
    return float(np.mean(values))


def compute(pred_NxT, gt_NxT, *, batch_size: int | None = None) -> dict[str, float]:
    """SR, accuracy, per-sample mIoU and, given a batch size, per-batch mIoU."""
    result = {key: float(values.mean()) for key, values in per_sample(pred_NxT, gt_NxT).items()}
    if batch_size is not None:
        result["miou_batch"] = miou_per_batch(pred_NxT, gt_NxT, batch_size)
    return result


def resample_indices(n: int, *, groups=None, num_resamples: int = 1000, seed: int = 0) -> list[np.ndarray]:
    """Bootstrap resamples of n samples. With groups [N] (e.g. the video of each window), whole groups are drawn
    with replacement (a cluster bootstrap: windows of one video are not independent)."""
    rng = np.random.default_rng(seed)
    if groups is None:
        return list(rng.integers(0, n, (num_resamples, n)))
    groups = np.asarray(groups)
    if groups.shape != (n,):
        raise ValueError(f"groups must have one entry per sample, shape ({n},), got {groups.shape}")
    order = np.argsort(groups, kind="stable")
    members = np.split(order, np.flatnonzero(np.diff(groups[order])) + 1)
    draws = rng.integers(0, len(members), (num_resamples, len(members)))
    return [np.concatenate([members[g] for g in draw]) for draw in draws]


def bootstrap(
    pred_NxT, gt_NxT, indices: list[np.ndarray], *, batch_size: int | None = None, seed: int = 0
) -> dict[str, np.ndarray]:
    """Every metric of `compute` on each resample: [R] per metric; pass the same `indices` and seed to every
    planner for paired differences. Per-batch mIoU is a mean over batches whose value depends on which samples share
    one, so its unit of resampling is the batch: R draws of whole batches (seeded), not of samples."""
    pred_SxNxT, gt_NxT = _check(pred_NxT, gt_NxT)
    values = per_sample(pred_SxNxT, gt_NxT)
    result = {key: np.array([v[idx].mean() for idx in indices]) for key, v in values.items()}
    if batch_size is not None:
        ious, sizes = _batch_ious(pred_SxNxT, gt_NxT, batch_size)
        draws_RxB = np.random.default_rng(seed).integers(0, len(ious), (len(indices), len(ious)))
        result["miou_batch"] = (ious[draws_RxB] * sizes[draws_RxB]).sum(1) / sizes[draws_RxB].sum(1)
    return result


def seed_interval(values, level: float = 0.95) -> tuple[float, float]:
    """The Student-t interval of the mean of a few independent runs (seeds): mean +- t * sd / sqrt(n)."""
    values = np.asarray(values, np.float64)
    n = len(values)
    if n < 2:
        raise ValueError(f"an interval across seeds needs at least 2 of them, got {n}")
    half = _t_quantile((1 + level) / 2, n - 1) * values.std(ddof=1) / np.sqrt(n)
    return float(values.mean() - half), float(values.mean() + half)


def _t_quantile(q: float, df: int) -> float:
    """The q quantile (q > 0.5) of Student's t with df degrees of freedom, by bisection on its CDF."""
    cdf = lambda t: 1 - 0.5 * float(jax.scipy.special.betainc(df / 2, 0.5, df / (df + t * t)))  # noqa: E731
    low, high = 0.0, 1e3
    for _ in range(100):
        middle = (low + high) / 2
        low, high = (middle, high) if cdf(middle) < q else (low, middle)
    return (low + high) / 2


def interval(values_R: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """The percentile bootstrap interval."""
    low, high = np.quantile(values_R, [(1 - level) / 2, (1 + level) / 2])
    return float(low), float(high)


def paired_difference(a_N, b_N, indices: list[np.ndarray], level: float = 0.95) -> tuple[float, tuple[float, float]]:
    """mean(a - b) over N paired outcomes (two planners on the same samples) and its percentile bootstrap interval
    over the resamples `indices` (pass the draws each planner's own interval used)."""
    a_N, b_N = np.asarray(a_N, np.float64), np.asarray(b_N, np.float64)
    if a_N.ndim != 1 or a_N.shape != b_N.shape:
        raise ValueError(f"paired outcomes must be two [N] arrays of one length, got {a_N.shape} and {b_N.shape}")
    d_N = a_N - b_N
    return float(d_N.mean()), interval(np.array([d_N[i].mean() for i in indices]), level)


def planner_table(
    plans: dict[str, np.ndarray],
    gt_NxT,
    comparisons: list[tuple[str, str]],
    *,
    groups=None,
    batch_size: int | None = None,
    num_resamples: int = 1000,
    level: float = 0.95,
    seed: int = 0,
) -> tuple[list[dict], list[dict]]:
    """Every metric of each planner's plans [N, T] with its bootstrap interval (one row per planner, in order), and
    for each (a, b) of `comparisons` the paired difference a - b: the same resamples (of `groups`, e.g. videos) for
    every planner, so the interval of a difference is that of its resampled differences."""
    indices = resample_indices(len(np.asarray(gt_NxT)), groups=groups, num_resamples=num_resamples, seed=seed)
    points = {name: compute(pred, gt_NxT, batch_size=batch_size) for name, pred in plans.items()}
    samples = {name: bootstrap(pred, gt_NxT, indices, batch_size=batch_size, seed=seed) for name, pred in plans.items()}
    keys = list(next(iter(points.values())))

    def row(head: dict, point: dict, resampled: dict) -> dict:
        for key in keys:
            head[key], head[f"{key}_interval"] = point[key], interval(resampled[key], level)
        return head

    rows = [row({"method": name}, points[name], samples[name]) for name in plans]
    differences = [
        row(
            {"method": a, "baseline": b},
            {key: points[a][key] - points[b][key] for key in keys},
            {key: samples[a][key] - samples[b][key] for key in keys},
        )
        for a, b in comparisons
    ]
    return rows, differences


# Plan-level probabilities: the K beams of a search, their log-probabilities under the model, and the true plan's.


def top_k_success(beams_NxKxT, gt_NxT, live_NxK=None) -> np.ndarray:
    """[N] bool: the true plan is among the (live) beams of each sample; its mean is top-K SR."""
    beams, gt_NxT = np.asarray(beams_NxKxT), np.asarray(gt_NxT)
    hit_NxK = (beams == gt_NxT[:, None]).all(-1)
    return (hit_NxK if live_NxK is None else hit_NxK & live_NxK).any(1)


def beam_probabilities(log_prob_NxK, temperature: float = 1.0) -> np.ndarray:
    """[N, K]: the beams' probabilities renormalised over the live ones (log_prob -inf: no beam), softmax of
    log_prob / temperature; the distribution over plans that the beams stand for."""
    x = np.asarray(log_prob_NxK, np.float64) / temperature
    x = x - x.max(1, keepdims=True)
    weights = np.where(np.isfinite(x), np.exp(x), 0.0)
    return weights / weights.sum(1, keepdims=True)


def calibration_bins(confidence_N, correct_N, num_bins: int = 15) -> dict[str, np.ndarray]:
    """Equal-width confidence bins on [0, 1]: each bin's count, mean confidence and accuracy (NaN when empty)."""
    confidence_N, correct_N = np.asarray(confidence_N, np.float64), np.asarray(correct_N, np.float64)
    bin_N = np.minimum((confidence_N * num_bins).astype(int), num_bins - 1)
    count = np.bincount(bin_N, minlength=num_bins)
    with np.errstate(invalid="ignore"):
        return {
            "count": count,
            "confidence": np.bincount(bin_N, confidence_N, num_bins) / count,
            "accuracy": np.bincount(bin_N, correct_N, num_bins) / count,
        }


def expected_calibration_error(confidence_N, correct_N, num_bins: int = 15) -> float:
    """ECE: sum over equal-width bins of |bin| / N * |accuracy - mean confidence| (Guo et al. 2017)."""
    bins = calibration_bins(confidence_N, correct_N, num_bins)
    full = bins["count"] > 0
    gap = np.abs(bins["accuracy"][full] - bins["confidence"][full])
    return float((bins["count"][full] * gap).sum() / bins["count"].sum())


def _log_loss(confidence_N, correct_N) -> float:
    p = np.clip(confidence_N, 1e-12, 1 - 1e-12)
    return -float(np.mean(correct_N * np.log(p) + (1 - correct_N) * np.log1p(-p)))


TEMPERATURES = tuple(float(t) for t in np.geomspace(0.05, 20.0, 81))


def fit_temperature(log_prob_NxK, correct_N) -> float:
    """The temperature of beam_probabilities whose best-beam probability has the lowest log-loss against whether
    the best beam is right (chosen on a grid, on validation plans)."""
    correct_N = np.asarray(correct_N, np.float64)
    return min(TEMPERATURES, key=lambda t: _log_loss(beam_probabilities(log_prob_NxK, t)[:, 0], correct_N))


def platt_scale(confidence_N, slope: float, intercept: float) -> np.ndarray:
    """Platt scaling of a probability: sigmoid(slope * logit(confidence) + intercept)."""
    p = np.clip(np.asarray(confidence_N, np.float64), 1e-12, 1 - 1e-12)
    return np.exp(-np.logaddexp(0.0, -(slope * (np.log(p) - np.log1p(-p)) + intercept)))


PLATT_SLOPES = tuple(float(a) for a in np.geomspace(0.1, 10.0, 41))
PLATT_INTERCEPTS = tuple(float(b) for b in np.linspace(-4.0, 4.0, 81))


def fit_platt(confidence_N, correct_N) -> tuple[float, float]:
    """(slope, intercept) of platt_scale with the lowest log-loss against correct_N (chosen on a grid, on validation
    plans; ties: the first in slope, then intercept order)."""
    correct_N = np.asarray(correct_N, np.float64)
    grid = [(a, b) for a in PLATT_SLOPES for b in PLATT_INTERCEPTS]
    return min(grid, key=lambda ab: _log_loss(platt_scale(confidence_N, *ab), correct_N))


def held_out_ece(fit, confidence, log_prob_NxK, correct_N, groups_N, *, halvings: int, seed: int) -> np.ndarray:
    """[2 * halvings]: the ECE of a calibration map on data it was not fitted on. Each random halving of the groups
    (e.g. the validation videos) fits it on one half (params = fit(log_prob, correct)) and measures the ECE of
    confidence(log_prob, params) on the other, both ways. NaN with fewer than two groups (no halving)."""
    log_prob_NxK, correct_N, groups_N = np.asarray(log_prob_NxK), np.asarray(correct_N), np.asarray(groups_N)
    rng, groups = np.random.default_rng(seed), np.unique(groups_N)
    if len(groups) < 2:
        return np.full(2 * halvings, np.nan)
    out = []
    for _ in range(halvings):
        first = np.isin(groups_N, rng.permutation(groups)[: len(groups) // 2])
        for fit_on, measure_on in ((first, ~first), (~first, first)):
            params = fit(log_prob_NxK[fit_on], correct_N[fit_on])
            out.append(expected_calibration_error(confidence(log_prob_NxK[measure_on], params), correct_N[measure_on]))
    return np.asarray(out)


def plan_distribution(beams_NxKxT, weights_NxK, gt_NxT, num_actions: int) -> dict[str, np.ndarray]:
    """PDPP's probabilistic metrics (also P3IV's and SCHEMA's `uncertain.py`), per sample [N], with the K beams
    weighted by their renormalised probabilities standing for the sampled plans. The reference plans of a sample are
    the true plans of all N samples with its first and last action. Mode precision: the probability of beams that
    are reference plans; mode recall: the share of reference plans (counted with repeats) among the beams of
    non-zero weight; KL and NLL: between per-position action histograms, each scaled by 10 and softmaxed over the
    actions as their code does, KL(reference || beams) and the cross-entropy, averaged over the T positions."""
    beams, weights, gt_NxT = np.asarray(beams_NxKxT), np.asarray(weights_NxK, np.float64), np.asarray(gt_NxT)
    n, k, t = beams.shape
    ends_N = gt_NxT[:, 0] * num_actions + gt_NxT[:, -1]
    precision, recall = np.zeros(n), np.zeros(n)
    for i in range(n):
        reference_RxT = gt_NxT[ends_N == ends_N[i]]
        precision[i] = weights[i][(beams[i][:, None] == reference_RxT[None]).all(-1).any(1)].sum()
        recall[i] = (reference_RxT[:, None] == beams[i][weights[i] > 0][None]).all(-1).any(1).mean()
    _, group_N = np.unique(ends_N, return_inverse=True)
    positions = np.tile(np.arange(t), n)
    counts_GxTxV = np.zeros((group_N.max() + 1, t, num_actions))
    np.add.at(counts_GxTxV, (np.repeat(group_N, t), positions, gt_NxT.ravel()), 1.0)
    ref_NxTxV = (counts_GxTxV / counts_GxTxV.sum(-1, keepdims=True))[group_N]
    beam_NxTxV = np.zeros((n, t, num_actions))
    np.add.at(beam_NxTxV, (np.repeat(np.arange(n), k * t), np.tile(np.arange(t), n * k), beams.ravel()),
              np.repeat(weights.ravel(), t))  # fmt: skip
    log_ref, log_beam = (np.asarray(jax.nn.log_softmax(10 * x, -1), np.float64) for x in (ref_NxTxV, beam_NxTxV))
    return {
        "mode_precision": precision,
        "mode_recall": recall,
        "kl": (np.exp(log_ref) * (log_ref - log_beam)).sum(-1).mean(-1),
        "nll": -(np.exp(log_ref) * log_beam).sum(-1).mean(-1),
    }
