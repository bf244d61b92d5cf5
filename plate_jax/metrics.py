"""Planning metrics on predicted and true plans [N, T] (protocols: ../shared/PRIOR_ART.md).

SR: a plan counts only if every step is right. Accuracy: micro, over all N*T steps. mIoU: per sample, the set IoU of
the predicted and the true actions of each plan, averaged (the headline; PDPP's "MIoU2").
"""

import numpy as np


def success_rate(pred_NxT: np.ndarray, gt_NxT: np.ndarray) -> float:
    return float(np.mean(np.all(pred_NxT == gt_NxT, axis=1)))


def accuracy(pred_NxT: np.ndarray, gt_NxT: np.ndarray) -> float:
    return float(np.mean(pred_NxT == gt_NxT))


def miou_per_sample(pred_NxT: np.ndarray, gt_NxT: np.ndarray) -> float:
    ious = [
        len(set(p) & set(g)) / len(set(p) | set(g)) for p, g in zip(pred_NxT.tolist(), gt_NxT.tolist(), strict=True)
    ]
    return float(np.mean(ious))


def plan_metrics(pred_NxT: np.ndarray, gt_NxT: np.ndarray) -> dict[str, float]:
    pred_NxT, gt_NxT = np.asarray(pred_NxT), np.asarray(gt_NxT)
    if pred_NxT.shape != gt_NxT.shape:
        raise ValueError(f"predicted plans {pred_NxT.shape} and true plans {gt_NxT.shape} differ in shape")
    return {
        "sr": success_rate(pred_NxT, gt_NxT),
        "accuracy": accuracy(pred_NxT, gt_NxT),
        "miou": miou_per_sample(pred_NxT, gt_NxT),
    }
