"""Vector map metric (SparseDrive's map mAP; the MapTR / VectorMapNet protocol).

Protocol (../shared/notes/metrics.md, "Vector mapping"):

* Classes `rctad.config.MAP_CLASSES` (ped_crossing, divider, boundary); polylines in the ego frame
  inside the map range. Predicted and GT polylines are both resampled to `RESAMPLE_POINTS` points
  evenly spaced along their arc length before any distance is taken (so point spacing does not matter).
* Chamfer distance between two polylines A, B: the mean of the two directed means,
  CD = (mean_a min_b |a - b| + mean_b min_a |a - b|) / 2 (metres).
* Per class and threshold (0.5, 1.0, 1.5 m), per sample: predictions in descending score order; each
  one's nearest GT (by CD) is a TP when CD <= threshold and that GT is not yet taken, otherwise an FP
  (VOC-style: a prediction whose nearest GT is taken does not fall back to the next one).
* All predictions of the class over the split, sorted by score, give the precision/recall curve;
  AP is the VOC "area" AP (precision made monotone from the right, summed over recall steps).
* mAP = mean of the 9 APs (3 classes x 3 thresholds). A class with no GT polyline in the whole split
  has no AP (None) and is left out of the mean; on nuScenes-like data every class is present.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Mapping, Sequence

import numpy as np
from scipy.spatial.distance import cdist

from rctad.config import MAP_CLASSES
from rctad.data.records import SampleRecord
from rctad.evaluation.block import known_and_extra

THRESHOLDS = (0.5, 1.0, 1.5)
RESAMPLE_POINTS = 100
PROTOCOL = "MapTR/VectorMapNet Chamfer AP (0.5/1.0/1.5 m, greedy by score, VOC area AP)"


@dataclass
class MapPrediction:
    label: str                  # a MAP_CLASSES name
    score: float
    points: np.ndarray          # (P, 2) ego frame


def resample_polyline(points: np.ndarray, n: int = RESAMPLE_POINTS) -> np.ndarray:
    """(P, 2) polyline -> (n, 2) points evenly spaced along its arc length (a point is repeated)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)  # (P - 1,)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    if len(pts) == 1 or arc[-1] <= 0:
        return np.repeat(pts[:1], n, axis=0)
    s = np.linspace(0.0, arc[-1], n)
    return np.stack([np.interp(s, arc, pts[:, 0]), np.interp(s, arc, pts[:, 1])], axis=1)


def chamfer_matrix(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """(M, n, 2) and (N, n, 2) resampled polylines -> (M, N) symmetric Chamfer distances."""
    m, n = pred.shape[:2]
    flat = pred.reshape(-1, 2)  # (M * n, 2)
    out = np.zeros((m, len(gt)))
    for j, g in enumerate(gt):  # one GT at a time keeps memory at (M * n, n)
        d = cdist(flat, g).reshape(m, n, -1)  # (M, n, n_gt)
        out[:, j] = (d.min(axis=2).mean(axis=1) + d.min(axis=1).mean(axis=1)) / 2
    return out


def match_sample(scores: np.ndarray, dist: np.ndarray, threshold: float) -> np.ndarray:
    """(M,) scores, (M, N) Chamfer matrix -> (M,) bool TP flags (VOC-style greedy, module doc)."""
    tp = np.zeros(len(scores), dtype=bool)
    if dist.shape[1] == 0:
        return tp
    nearest, nearest_d = dist.argmin(axis=1), dist.min(axis=1)
    covered = np.zeros(dist.shape[1], dtype=bool)
    for i in np.argsort(-scores, kind="stable"):
        if nearest_d[i] <= threshold and not covered[nearest[i]]:
            covered[nearest[i]] = True
            tp[i] = True
    return tp


def voc_ap(tp_sorted: np.ndarray, num_gt: int) -> float:
    """TP flags of all predictions in descending score order and the GT count -> VOC area AP."""
    if num_gt == 0:
        raise ValueError("AP is undefined without GT")
    if len(tp_sorted) == 0:
        return 0.0
    tps = np.cumsum(tp_sorted)
    fps = np.cumsum(~np.asarray(tp_sorted, dtype=bool))
    recall = tps / num_gt
    precision = tps / np.maximum(tps + fps, np.finfo(float).eps)
    mrec = np.concatenate([[0.0], recall, [1.0]])
    mpre = np.concatenate([[0.0], precision, [0.0]])
    mpre = np.maximum.accumulate(mpre[::-1])[::-1]  # monotone from the right
    idx = np.flatnonzero(mrec[1:] != mrec[:-1])
    return float(np.sum((mrec[idx + 1] - mrec[idx]) * mpre[idx + 1]))


@dataclass
class MappingResult:
    ap: dict[str, dict[str, float | None]]
    map: float | None
    num_gt: dict[str, int]
    num_pred: dict[str, int]
    protocol: str = PROTOCOL
    extra: dict = field(default_factory=dict)

    KEYS = ("protocol", "AP", "mAP", "num_gt", "num_pred")

    def to_dict(self) -> dict:
        """metrics.json's "mapping" block (docs/interfaces.md §4), `KEYS` in order, then `extra`."""
        return {"protocol": self.protocol, "AP": self.ap, "mAP": self.map,
                "num_gt": dict(self.num_gt), "num_pred": dict(self.num_pred), **self.extra}

    @classmethod
    def from_dict(cls, d: dict) -> "MappingResult":
        return cls(d["AP"], d["mAP"], d["num_gt"], d["num_pred"], d["protocol"], known_and_extra(d, cls.KEYS))


def _class_ap(samples: list[tuple[np.ndarray, np.ndarray, np.ndarray]], threshold: float, num_gt: int):
    scores, flags = [], []
    for pred_scores, dist, _ in samples:
        scores.append(pred_scores)
        flags.append(match_sample(pred_scores, dist, threshold))
    if num_gt == 0:
        return None
    scores, flags = np.concatenate(scores), np.concatenate(flags)
    return voc_ap(flags[np.argsort(-scores, kind="stable")], num_gt)


def evaluate_mapping(records: Iterable[SampleRecord], predictions: Mapping[str, Sequence[MapPrediction]],
                     classes: tuple[str, ...] = MAP_CLASSES) -> MappingResult:
    """Score per-sample polyline predictions (token -> list) against the records' GT polylines."""
    records = list(records)
    ap, num_gt, num_pred = {}, {}, {}
    for cls in classes:
        samples = []
        for r in records:
            gt = [resample_polyline(p) for p in r.polylines.get(cls, []) if len(p)]
            preds = [p for p in predictions.get(r.token, ()) if p.label == cls]
            pr = np.stack([resample_polyline(p.points) for p in preds]) if preds else np.zeros((0, RESAMPLE_POINTS, 2))
            g = np.stack(gt) if gt else np.zeros((0, RESAMPLE_POINTS, 2))
            dist = chamfer_matrix(pr, g) if len(pr) and len(g) else np.zeros((len(pr), len(g)))
            samples.append((np.array([p.score for p in preds], dtype=float), dist, g))
        num_gt[cls] = sum(len(s[2]) for s in samples)
        num_pred[cls] = sum(len(s[0]) for s in samples)
        ap[cls] = {f"{t:.1f}": _class_ap(samples, t, num_gt[cls]) for t in THRESHOLDS}
    values = [v for per in ap.values() for v in per.values() if v is not None]
    return MappingResult(ap, float(np.mean(values)) if values else None, num_gt, num_pred)


def polylines_from_json(polylines: Sequence[dict]) -> list[MapPrediction]:
    """mapping.jsonl `polylines` entries -> MapPrediction list; a label may be an index or a name."""
    out = []
    for p in polylines:
        label = p["label"] if isinstance(p["label"], str) else MAP_CLASSES[int(p["label"])]
        out.append(MapPrediction(label, float(p["score"]), np.asarray(p["points"], dtype=np.float64)))
    return out
