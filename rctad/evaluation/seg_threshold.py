"""Per-class thresholds of the BEV segmentation probabilities (not in the paper; docs/paper-to-code.md).

The Detection & Segmentation Head gives a probability per class and BEV cell (sigmoid of Eq. 14's
logits); a mask is the cells whose probability exceeds a threshold, 0.5 by default for every class.
`decode.seg_thresholds` sets one threshold for all classes or one per `SEG_CLASSES` (empty: 0.5), so a
class trained with a large positive weight (the pedestrian cells of `loss.seg_pos_weight`), whose
probabilities run high, can be cut where its IoU is best.

Calibration (benchmarks/calibrate_seg.py) runs on the TRAINING split, never on val: `ThresholdSweep`
accumulates, for every candidate threshold and class, the intersection and union over the split exactly
as Table IV accumulates them (rctad/evaluation/segmentation.py: total intersection / total union), and
`choose_thresholds` takes each class's best candidate (IoU_c depends on class c's threshold alone, so
the per-class choices maximise the mIoU of the split together).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rctad.config import SEG_CLASSES

DEFAULT_THRESHOLD = 0.5   # a mask is probability > 0.5 unless decode.seg_thresholds says otherwise


def class_thresholds(thresholds: tuple[float, ...], num_classes: int = len(SEG_CLASSES)) -> np.ndarray:
    """`decode.seg_thresholds` as one threshold per class, (C,): empty -> 0.5 each, one value -> that value each."""
    if len(thresholds) == 0:
        return np.full(num_classes, DEFAULT_THRESHOLD)
    if len(thresholds) == 1:
        return np.full(num_classes, float(thresholds[0]))
    if len(thresholds) != num_classes:
        raise ValueError(f"{len(thresholds)} segmentation thresholds for {num_classes} classes")
    return np.asarray(thresholds, dtype=np.float64)


def threshold_masks(prob: np.ndarray, thresholds: tuple[float, ...] = ()) -> np.ndarray:
    """(C, H, W) probabilities -> (C, H, W) uint8 masks, cell on where prob > its class's threshold
    (the threshold in the probabilities' dtype, as the sweep compares them)."""
    t = class_thresholds(thresholds, prob.shape[0]).astype(prob.dtype)
    return (prob > t[:, None, None]).astype(np.uint8)


@dataclass
class ThresholdSweep:
    """Split-accumulated intersection and union of `prob > t` against GT, per candidate t and class."""

    candidates: tuple[float, ...]
    classes: tuple[str, ...] = SEG_CLASSES
    intersection: np.ndarray = field(default=None)  # (T, C)
    union: np.ndarray = field(default=None)         # (T, C)
    num_samples: int = 0

    def __post_init__(self):
        shape = (len(self.candidates), len(self.classes))
        self.intersection = np.zeros(shape, dtype=np.int64)
        self.union = np.zeros(shape, dtype=np.int64)

    def add(self, prob: np.ndarray, gt: np.ndarray) -> None:
        """(C, H, W) probabilities and GT masks of one sample."""
        gt = np.asarray(gt).astype(bool)
        if prob.shape != gt.shape or prob.shape[0] != len(self.classes):
            raise ValueError(f"probabilities {prob.shape} and GT {gt.shape} must both be ({len(self.classes)}, H, W)")
        for i, t in enumerate(self.candidates):
            on = prob > np.asarray(t, dtype=prob.dtype)                       # (C, H, W)
            self.intersection[i] += (on & gt).sum(axis=(1, 2))
            self.union[i] += (on | gt).sum(axis=(1, 2))
        self.num_samples += 1

    def iou(self) -> np.ndarray:
        """(T, C) IoU of each candidate and class; NaN where the union is empty."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.union > 0, self.intersection / np.maximum(self.union, 1), np.nan)


def choose_thresholds(sweep: ThresholdSweep) -> tuple[float, ...]:
    """Each class's candidate of highest IoU; ties, and classes without any union, go to the candidate
    nearest 0.5 (the default)."""
    iou = sweep.iou()                                                         # (T, C)
    order = np.argsort([abs(t - DEFAULT_THRESHOLD) for t in sweep.candidates], kind="stable")
    chosen = []
    for c in range(iou.shape[1]):
        col = iou[order, c]
        best = int(order[int(np.nanargmax(col))]) if np.isfinite(col).any() else int(order[0])
        chosen.append(float(sweep.candidates[best]))
    return tuple(chosen)
