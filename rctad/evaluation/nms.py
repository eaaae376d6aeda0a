"""Class-wise circle NMS on decoded detections, and its radii calibrated on training frames.

Not in the paper: RCT-AD's detection head is a set predictor (Hungarian-matched queries) and the paper
names no post-processing. Ours seeds its queries from the dense heatmap's top-k cells and adds the
previous frame's track queries, so one object can come out of several queries. Circle NMS is the
post-processing of CenterPoint (Yin et al., CVPR 2021, "greedy NMS with a distance threshold in the
BEV plane", one radius per class): walk the boxes of one class by falling score and drop every box
whose BEV centre lies within that class's radius of a box already kept. `decode.det_nms_radii`
(metres per class in DETECTION_CLASSES order; empty, the default: no NMS, the paper's set output).

`choose_radii` picks each class's radius from candidates by that class's devkit AP on a training
split (never on val); the devkit matches per class, so each class's choice is independent of the others'.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from rctad.config import DETECTION_CLASSES


def circle_nms(xy: np.ndarray, scores: np.ndarray, labels: np.ndarray, radii: Sequence[float]) -> np.ndarray:
    """Greedy class-wise circle NMS. xy (N, 2) metres, scores (N,), labels (N,) class indices into
    DETECTION_CLASSES, radii one per class or one for all (0: keep every box of the class). Returns the kept indices by
    falling score (ties: the lower index first). A box is dropped when its centre distance to a kept box
    of its class is strictly below the radius."""
    order = np.argsort(-scores, kind="stable")
    kept: list[int] = []
    for c in np.unique(labels):
        radius = float(radii[int(c)] if len(radii) > 1 else radii[0])
        members = order[labels[order] == c]
        if radius <= 0.0:
            kept.extend(members.tolist())
            continue
        near = np.hypot(*(xy[members][:, None] - xy[members][None]).transpose(2, 0, 1)) < radius   # (M, M)
        alive = np.ones(len(members), dtype=bool)
        for a in range(len(members)):           # by falling score: a kept box drops its near followers
            if alive[a]:
                alive[a + 1:] &= ~near[a, a + 1:]
        kept.extend(members[alive].tolist())
    kept_arr = np.asarray(kept, dtype=np.int64)
    return kept_arr[np.argsort(-scores[kept_arr], kind="stable")] if len(kept_arr) else kept_arr


def nms_submission(submission: dict, radii: Sequence[float]) -> dict:
    """circle_nms applied to every sample of a devkit detection submission (global-frame centres)."""
    index = {name: i for i, name in enumerate(DETECTION_CLASSES)}
    results = {}
    for token, entries in submission["results"].items():
        if not entries:
            results[token] = []
            continue
        xy = np.array([e["translation"][:2] for e in entries], dtype=np.float64)
        scores = np.array([e["detection_score"] for e in entries], dtype=np.float64)
        labels = np.array([index[e["detection_name"]] for e in entries], dtype=np.int64)
        results[token] = [entries[i] for i in circle_nms(xy, scores, labels, radii)]
    return {**submission, "results": results}


def choose_radii(ap_by_radius: Mapping[float, Mapping[str, float | None]]) -> tuple[float, ...]:
    """Per class, the candidate radius with the highest AP (ties: the smallest radius; a class whose AP
    is undefined at every radius gets 0). ap_by_radius: radius -> {class: AP}."""
    radii = []
    for name in DETECTION_CLASSES:
        best_r, best_ap = 0.0, None
        for r in sorted(ap_by_radius):
            ap = ap_by_radius[r].get(name)
            if ap is not None and (best_ap is None or ap > best_ap):
                best_r, best_ap = float(r), float(ap)
        radii.append(best_r)
    return tuple(radii)


def calibrate_radii(submission: dict, dataroot: str, version: str, split: str,
                    candidates: Sequence[float]) -> tuple[tuple[float, ...], dict[float, dict]]:
    """Score `submission` (a training split's detections, no NMS) with the devkit after circle NMS at each
    candidate radius (0 included: no NMS) and choose each class's radius. Returns (radii, per-radius
    devkit results as dicts)."""
    from rctad.evaluation.detection import evaluate_detection
    results = {}
    for r in sorted({0.0, *map(float, candidates)}):
        radii = [r] * len(DETECTION_CLASSES)
        results[r] = evaluate_detection(nms_submission(submission, radii), dataroot, version, split).to_dict()
    return choose_radii({r: d["per_class_AP"] for r, d in results.items()}), results
