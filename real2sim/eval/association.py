"""Instance association: predicted objects to reference instances by projected-mask IoU.

Protocol (paper): predicted objects are rendered into the input camera, predictions are matched
to reference instances by Hungarian matching on the IoU of the projected masks, zero-overlap pairs
are rejected and unmatched targets score 0.

Choices where the paper is silent (tested in tests/test_eval_association.py):
- The projected mask of a prediction is its *visible* projection: all predicted objects and the
  predicted environment are rendered together with a z-buffer and a pixel belongs to the front-most
  predicted object. The reference mask is the target's visible (modal) instance mask, so both
  sides describe what the camera sees.
- Hungarian matching maximises the summed IoU (scipy ``linear_sum_assignment``); any assigned
  pair whose IoU is 0 (no shared pixel) is dropped, leaving both sides unmatched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from real2sim.errors import InputError


@dataclass(frozen=True)
class Match:
    """One accepted prediction-target pair.

    Attributes:
        pred: index into the prediction list; target: index into the target list;
        iou: projected-mask IoU in (0, 1].
    """

    pred: int
    target: int
    iou: float


def iou_matrix_from_labels(
    pred_label: np.ndarray, n_pred: int, target_masks: list[np.ndarray]
) -> np.ndarray:
    """IoU of every predicted visible mask with every target mask.

    Args:
        pred_label: (H, W) int, index of the front-most predicted object per pixel; values outside
            [0, n_pred) (background, environment) belong to no prediction.
        n_pred: number of predictions P.
        target_masks: T masks, each (H, W) bool (the reference visible instance masks).

    Returns:
        (P, T) float64 IoU matrix.
    """
    lab = np.asarray(pred_label).ravel()
    T = len(target_masks)
    out = np.zeros((n_pred, T))
    if n_pred == 0 or T == 0:
        return out
    valid = (lab >= 0) & (lab < n_pred)
    pred_area = np.bincount(lab[valid], minlength=n_pred)[:n_pred]
    for j, m in enumerate(target_masks):
        m = np.asarray(m, bool).ravel()
        if m.shape != lab.shape:
            raise InputError(
                f"Target mask {j} has {m.size} pixels, the render has {lab.size}; "
                "masks and camera must have the same image size."
            )
        inter = np.bincount(lab[valid & m], minlength=n_pred)[:n_pred]
        union = pred_area + m.sum() - inter
        with np.errstate(divide="ignore", invalid="ignore"):
            out[:, j] = np.where(union > 0, inter / np.maximum(union, 1), 0.0)
    return out


def iou_matrix(pred_masks: list[np.ndarray], target_masks: list[np.ndarray]) -> np.ndarray:
    """(P, T) IoU of arbitrary (possibly overlapping) (H, W) bool masks."""
    out = np.zeros((len(pred_masks), len(target_masks)))
    for i, p in enumerate(pred_masks):
        p = np.asarray(p, bool)
        for j, t in enumerate(target_masks):
            t = np.asarray(t, bool)
            u = np.logical_or(p, t).sum()
            out[i, j] = np.logical_and(p, t).sum() / u if u else 0.0
    return out


def hungarian_match(iou: np.ndarray) -> list[Match]:
    """Hungarian matching maximising total IoU; zero-overlap pairs are rejected.

    Args:
        iou: (P, T) IoU matrix, predictions by targets.

    Returns:
        Accepted matches sorted by target index.
    """
    iou = np.asarray(iou, np.float64)
    if iou.ndim != 2:
        raise InputError(f"IoU matrix must be 2-D (P, T), got shape {iou.shape}.")
    if iou.size == 0:
        return []
    rows, cols = linear_sum_assignment(-iou)
    out = [Match(int(r), int(c), float(iou[r, c])) for r, c in zip(rows, cols) if iou[r, c] > 0]
    return sorted(out, key=lambda m: m.target)
