"""BEV segmentation metric of Table IV: IoU per class and mIoU.

Protocol (../shared/notes/metrics.md, "Table IV"): binary masks per class on the preset's BEV grid
in the ego frame (`rctad.geometry.BevGrid`: a square of side 2 * range metres, H x W cells), classes
`rctad.config.SEG_CLASSES` (map layers drivable_area, ped_crossing, walkway, divider; box layers
vehicle, pedestrian). Predictions are thresholded at 0.5 before they reach this module.

IoU is accumulated over the whole split: IoU_c = (sum over samples of |pred_c & gt_c|) /
(sum over samples of |pred_c | gt_c|), not a mean of per-sample IoUs (the BEVFormer / UniAD /
LSS convention). A class whose total union is empty has no IoU (None) and is left out of the mIoU,
which is the mean over the classes that have one.

Breakdown by range (not in the paper; read beside Table IV): the same accumulation restricted to the
cells whose centre lies in a square ring of the ego, Chebyshev distance max(|x|, |y|) in
[0, 15), [15, 30) and [30, range] m (`RANGE_EDGES_M`). It shows where on the grid a model fails: at
128 x 352 input the ground beyond 30 m lies in a handful of image rows near the horizon.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from rctad.config import SEG_CLASSES
from rctad.errors import UserError
from rctad.evaluation.block import known_and_extra
from rctad.geometry import BevGrid

PROTOCOL = "IoU accumulated over the split (total intersection / total union per class)"
RANGE_EDGES_M = (15.0, 30.0)  # inner edges of the range bands, metres of Chebyshev distance
RANGE_DISTANCE = "max(|x|, |y|) of the cell centre, ego frame"


def range_bands(grid: BevGrid, edges: tuple[float, ...] = RANGE_EDGES_M) -> tuple[list[str], np.ndarray]:
    """-> band names ("0-15 m", ...) and (H, W) band index of every cell (max(|x|, |y|) of its centre,
    bands half-open [lo, hi)). Edges that would leave a band without cell centres are dropped, so every
    band holds cells; the names are the edges, the cells are those whose centre falls between them."""
    dist = np.abs(grid.cell_centers()).max(axis=-1)                          # (H, W)
    inner: list[float] = []
    for e in edges:
        lo = inner[-1] if inner else 0.0
        if ((dist >= lo) & (dist < e)).any() and (dist >= e).any():
            inner.append(float(e))
    bounds = [0.0, *inner, float(grid.range)]
    names = [f"{lo:g}-{hi:g} m" for lo, hi in zip(bounds[:-1], bounds[1:])]
    return names, np.searchsorted(np.asarray(inner), dist, side="right")


def _iou_and_mean(inter: np.ndarray, union: np.ndarray, classes) -> tuple[dict, float | None]:
    iou = {c: (float(i / u) if u > 0 else None) for c, i, u in zip(classes, inter, union)}
    defined = [v for v in iou.values() if v is not None]
    return iou, (float(np.mean(defined)) if defined else None)


@dataclass
class SegmentationResult:
    iou: dict[str, float | None]
    miou: float | None
    grid: dict
    num_samples: int
    by_range: dict[str, dict] = field(default_factory=dict)  # band name -> {"IoU": {...}, "mIoU": m}
    protocol: str = PROTOCOL
    extra: dict = field(default_factory=dict)

    KEYS = ("protocol", "grid", "IoU", "mIoU", "num_samples", "by_range")

    def to_dict(self) -> dict:
        """metrics.json's "segmentation" block (docs/interfaces.md §4), `KEYS` in order ("by_range" only
        with bands), then `extra`."""
        out = {"protocol": self.protocol, "grid": self.grid, "IoU": dict(self.iou), "mIoU": self.miou,
               "num_samples": self.num_samples}
        if self.by_range:
            out["by_range"] = {"distance": RANGE_DISTANCE, "bands": self.by_range}
        return {**out, **self.extra}

    @classmethod
    def from_dict(cls, d: dict) -> "SegmentationResult":
        bands = d["by_range"]["bands"] if "by_range" in d else {}
        return cls(d["IoU"], d["mIoU"], d["grid"], d["num_samples"], bands, d["protocol"], known_and_extra(d, cls.KEYS))


def grid_dict(grid: BevGrid) -> dict:
    rx, ry = grid.resolution
    return {"range_m": float(grid.range), "hw": [int(grid.hw[0]), int(grid.hw[1])],
            "resolution_m": [float(rx), float(ry)], "frame": "ego, row +x forward, column +y left"}


@dataclass
class SegmentationAccumulator:
    """Sums intersections and unions per class over the samples added; given a grid, also per range band."""

    classes: tuple[str, ...] = SEG_CLASSES
    grid: BevGrid | None = None
    intersection: np.ndarray = field(default=None)  # (C,)
    union: np.ndarray = field(default=None)         # (C,)
    num_samples: int = 0

    def __post_init__(self):
        if self.intersection is None:
            self.intersection = np.zeros(len(self.classes), dtype=np.int64)
            self.union = np.zeros(len(self.classes), dtype=np.int64)
        self.band_names, self.band_of_cell = range_bands(self.grid) if self.grid is not None else ([], None)
        self.band_inter = np.zeros((len(self.band_names), len(self.classes)), dtype=np.int64)  # (K, C)
        self.band_union = np.zeros_like(self.band_inter)                                       # (K, C)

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
        inter, union = (pred & gt).sum(axis=0), (pred | gt).sum(axis=0)       # (C, H, W) counts
        self.intersection += inter.sum(axis=(1, 2))
        self.union += union.sum(axis=(1, 2))
        self.num_samples += pred.shape[0]
        if self.band_of_cell is not None:
            if self.band_of_cell.shape != pred.shape[2:]:
                raise ValueError(f"segmentation masks are {pred.shape[2:]}, the grid is {self.band_of_cell.shape}")
            for k in range(len(self.band_names)):
                in_band = self.band_of_cell == k                              # (H, W)
                self.band_inter[k] += inter[:, in_band].sum(axis=1)
                self.band_union[k] += union[:, in_band].sum(axis=1)

    def result(self, grid: BevGrid | dict | None = None) -> SegmentationResult:
        iou, miou = _iou_and_mean(self.intersection, self.union, self.classes)
        grid = self.grid if grid is None else grid
        g = grid_dict(grid) if isinstance(grid, BevGrid) else (grid or {})
        bands = {}
        for name, inter, union in zip(self.band_names, self.band_inter, self.band_union):
            b_iou, b_miou = _iou_and_mean(inter, union, self.classes)
            bands[name] = {"IoU": b_iou, "mIoU": b_miou}
        return SegmentationResult(iou, miou, g, self.num_samples, bands)


def evaluate_segmentation(pred: np.ndarray, gt: np.ndarray, grid: BevGrid | dict | None = None,
                          classes: tuple[str, ...] = SEG_CLASSES) -> SegmentationResult:
    """(S, C, H, W) predicted and GT masks over a split -> per-class IoU and mIoU."""
    acc = SegmentationAccumulator(classes, grid if isinstance(grid, BevGrid) else None)
    acc.add(pred, gt)
    return acc.result(grid)


def evaluate_saved(path: Path, tokens: Sequence[str], pred: np.ndarray, grid: np.ndarray,
                   records: Sequence) -> SegmentationResult | None:
    """A saved segmentation.npz (`rctad.evaluation.predictions.read_segmentation`: tokens, masks, [range, H,
    W]) against the records' GT masks; None where no record with GT masks has a prediction."""
    index = {t: i for i, t in enumerate(tokens)}
    bev = None if math.isnan(grid[0]) else BevGrid(float(grid[0]), (int(grid[1]), int(grid[2])))
    acc = SegmentationAccumulator(grid=bev)
    for r in records:
        if r.seg is None or r.token not in index:
            continue
        p = pred[index[r.token]]
        if p.shape != np.shape(r.seg):
            raise UserError(f"{path}: masks of sample {r.token} are {p.shape}, the GT grid is {np.shape(r.seg)}; "
                            f"score with the preset whose data.bev_hw made the predictions")
        acc.add(p, r.seg)
    if acc.num_samples == 0:
        return None
    g = grid_dict(bev) if bev is not None else {
        "range_m": None, "hw": [int(grid[1]), int(grid[2])], "frame": "ego, row +x forward, column +y left"}
    return acc.result(g)
