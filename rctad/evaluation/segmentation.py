"""BEV segmentation metric of Table IV: IoU per class and mIoU.

Protocol (../shared/notes/metrics.md, "Table IV"): binary masks per class on the preset's BEV grid
in the ego frame (`rctad.geometry.BevGrid`: a square of side 2 * range metres, H x W cells), classes
`rctad.config.SEG_CLASSES` (map layers drivable_area, ped_crossing, walkway, divider; box layers
vehicle, pedestrian). Predictions are thresholded at 0.5 before they reach this module.

IoU is accumulated over the whole split: IoU_c = (sum over samples of |pred_c & gt_c|) /
(sum over samples of |pred_c | gt_c|), not a mean of per-sample IoUs (the BEVFormer / UniAD /
LSS convention). A class whose total union is empty has no IoU (None) and is left out of the mIoU,
which is the mean over the classes that have one.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rctad.config import SEG_CLASSES
from rctad.geometry import BevGrid

PROTOCOL = "IoU accumulated over the split (total intersection / total union per class)"


@dataclass
class SegmentationResult:
    iou: dict[str, float | None]
    miou: float | None
    grid: dict
    num_samples: int

    def to_dict(self) -> dict:
        return {"protocol": PROTOCOL, "grid": self.grid, "IoU": dict(self.iou), "mIoU": self.miou,
                "num_samples": self.num_samples}


def grid_dict(grid: BevGrid) -> dict:
    rx, ry = grid.resolution
    return {"range_m": float(grid.range), "hw": [int(grid.hw[0]), int(grid.hw[1])],
            "resolution_m": [float(rx), float(ry)], "frame": "ego, row +x forward, column +y left"}


@dataclass
class SegmentationAccumulator:
    """Sums intersections and unions per class over the samples added."""

    classes: tuple[str, ...] = SEG_CLASSES
    intersection: np.ndarray = field(default=None)  # (C,)
    union: np.ndarray = field(default=None)         # (C,)
    num_samples: int = 0

    def __post_init__(self):
        if self.intersection is None:
            self.intersection = np.zeros(len(self.classes), dtype=np.int64)
            self.union = np.zeros(len(self.classes), dtype=np.int64)

    def add(self, pred: np.ndarray, gt: np.ndarray) -> None:
        """(C, H, W) predicted and GT masks (bool or 0/1) of one sample; or (S, C, H, W) of many."""
        pred = np.asarray(pred).astype(bool)
        gt = np.asarray(gt).astype(bool)
        if pred.shape != gt.shape:
            raise ValueError(f"segmentation prediction {pred.shape} and GT {gt.shape} differ in shape")
        if pred.ndim == 3:
            pred, gt = pred[None], gt[None]
        if pred.shape[1] != len(self.classes):
            raise ValueError(f"segmentation masks have {pred.shape[1]} classes, expected {len(self.classes)}")
        self.intersection += (pred & gt).sum(axis=(0, 2, 3))
        self.union += (pred | gt).sum(axis=(0, 2, 3))
        self.num_samples += pred.shape[0]

    def result(self, grid: BevGrid | dict | None = None) -> SegmentationResult:
        iou = {c: (float(i / u) if u > 0 else None)
               for c, i, u in zip(self.classes, self.intersection, self.union)}
        defined = [v for v in iou.values() if v is not None]
        miou = float(np.mean(defined)) if defined else None
        g = grid_dict(grid) if isinstance(grid, BevGrid) else (grid or {})
        return SegmentationResult(iou, miou, g, self.num_samples)


def evaluate_segmentation(pred: np.ndarray, gt: np.ndarray, grid: BevGrid | dict | None = None,
                          classes: tuple[str, ...] = SEG_CLASSES) -> SegmentationResult:
    """(S, C, H, W) predicted and GT masks over a split -> per-class IoU and mIoU."""
    acc = SegmentationAccumulator(classes)
    acc.add(pred, gt)
    return acc.result(grid)
