"""BEV-Planner's curb collision rate ("bev-planner-curb" protocol), after NVlabs/BEV-Planner
`mmdet3d/models/fbbev/planner_head/metric_stp3.py` (`PlanningMetric.evaluate_single_coll`,
`evaluate_coll(ignore_gt=False)`), `datasets/pipelines/loading.py` (`LoadFutBoxInfo`: the road boundaries
drawn into `gt_fut_segmentations_plus`) and `planner_head/AD_mlp.py` (`plan_obj_box_col_plus_{t}s`).

Rules, each as the reference applies it:
* Frame: the current ego frame (x forward); trajectories are the rear-axle plans (our ego frame).
* Raster: 1000 x 1000 cells of 0.1 m over [-50, 50] m (row = y, column = x); the GT vector map's
  `boundary` polylines (the contour of road segments and lanes, 20 points per line, in a 102.4 m
  (along x) x 50 m (along y) patch: `LoadVectorMap` with roi 102.4 m) drawn with `cv2.line`, thickness 1,
  after `(p - bx) / dx`, clipped to [0, 999] and cast to int. The same raster serves every future step.
* Ego cells: the 4.084 m x 1.85 m box with its centre 0.5 + 0.985793 m ahead of the origin (the
  reference's LiDAR-IMU distance), its cells (centres strictly inside), turned per step by the heading of
  that step's chord from the previous waypoint (the origin first), 0 when the chord is shorter than 1 m;
  turned cell coordinates rounded, the waypoint / 0.1 m added, truncated to int and clipped to the grid.
* A step collides when a cell of the ego meets a boundary cell; it counts only where the GT trajectory
  does not collide at that step. A frame collides at t when some step of 1..2t does (`.max()` over the
  steps); the rate at t is the share of the frames with a complete 6-step future, in percent.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from rctad.data.records import SampleRecord
from rctad.evaluation.protocols.common import HORIZON_STEPS, STEPS

REFERENCE = "BEV-Planner metric_stp3.py PlanningMetric.evaluate_coll(ignore_gt=False) on LoadFutBoxInfo's boundary raster"
LABEL = "BEV-Planner curb collision (0.1 m boundary raster, any step up to t)"
DX, BX, SIZE = 0.1, -50.0 + 0.05, 1000
EGO_LENGTH, EGO_WIDTH, EGO_OFFSET = 4.084, 1.85, 0.5 + 0.985793
MAP_PATCH = (51.2, 25.0)    # half extents |x|, |y| of the reference's vector-map patch (m)
MAP_POINTS = 20
MIN_CHORD = 1.0             # [m] shorter chords give heading 0


def ego_cells() -> np.ndarray:
    """(K, 2) cell offsets (x/dx, y/dx) of the ego box's cells, relative to the ego (reference's rc_ori)."""
    x_lo, x_hi = (np.array([-EGO_LENGTH / 2, EGO_LENGTH / 2]) + EGO_OFFSET - BX) / DX
    y_lo, y_hi = (np.array([-EGO_WIDTH / 2, EGO_WIDTH / 2]) - BX) / DX
    xs = np.arange(int(np.ceil(x_lo)), int(np.floor(x_hi)) + 1)
    ys = np.arange(int(np.ceil(y_lo)), int(np.floor(y_hi)) + 1)
    xs, ys = xs[(xs > x_lo) & (xs < x_hi)], ys[(ys > y_lo) & (ys < y_hi)]
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel()], axis=1) + BX / DX


def chord_headings(traj: np.ndarray) -> np.ndarray:
    """(T, 2) -> (T,) heading of each step's chord from the previous point (origin first); 0 below 1 m."""
    path = np.concatenate([np.zeros((1, 2)), np.asarray(traj, float)], axis=0)
    delta = np.diff(path, axis=0)
    yaw = np.arctan2(delta[:, 1], delta[:, 0])
    return np.where(np.linalg.norm(delta, axis=1) < MIN_CHORD, 0.0, yaw)


def boundary_raster(lines: Sequence[np.ndarray]) -> np.ndarray:
    """(1000, 1000) uint8, row = y index, column = x index: the boundary polylines drawn 1 cell wide."""
    import cv2
    grid = np.zeros((SIZE, SIZE), dtype=np.uint8)
    for line in lines:
        pts = np.clip((np.asarray(line, float) - BX) / DX, 0, SIZE - 1).astype(np.int32)  # (P, 2)
        for a, b in zip(pts[:-1], pts[1:]):
            cv2.line(grid, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), color=1, thickness=1)
    return grid


def collides(traj: np.ndarray, raster: np.ndarray) -> np.ndarray:
    """(T, 2) ego-frame trajectory -> (T,) bool: an ego cell on a boundary cell at that step."""
    cells = ego_cells()
    out = np.zeros(len(traj), dtype=bool)
    for t, (p, yaw) in enumerate(zip(np.asarray(traj, float), chord_headings(traj))):
        c, s = np.cos(yaw), np.sin(yaw)
        turned = np.round(cells @ np.array([[c, s], [-s, c]]) - BX / DX)  # row vectors turned by +yaw
        idx = (p / DX + turned).astype(np.int32)
        x, y = np.clip(idx[:, 0], 0, SIZE - 1), np.clip(idx[:, 1], 0, SIZE - 1)
        out[t] = bool(raster[y, x].any())
    return out


def frame_rates(plan: np.ndarray, gt: np.ndarray, raster: np.ndarray) -> dict[str, bool]:
    """One frame -> {"1s", "2s", "3s"}: a counted curb collision at some step up to t."""
    hit = collides(plan, raster) & ~collides(gt, raster)
    return {h: bool(hit[:n].any()) for h, n in HORIZON_STEPS.items()}


def local_boundaries(dataroot, record: SampleRecord) -> list[np.ndarray]:
    """The record's `boundary` polylines in the reference's patch, 20 points each (rctad.data.maps)."""
    from rctad.data.maps import map_index, vector_polylines
    index = map_index(str(dataroot), record.location)
    return vector_polylines(index, record.ego_to_global, MAP_PATCH, MAP_POINTS)["boundary"]


def evaluate(records: Sequence[SampleRecord], plans: Mapping[str, np.ndarray], dataroot,
             tokens: set[str] | None = None) -> dict:
    """metrics.json protocols.planning["bev-planner-curb"]: curb collision rate at 1 / 2 / 3 s (percent)."""
    rows, skipped, missing = [], 0, 0
    for rec in records:
        if tokens is not None and rec.token not in tokens:
            continue
        if len(rec.ego_future_mask) < STEPS or not np.asarray(rec.ego_future_mask, bool)[:STEPS].all():
            skipped += 1
            continue
        if rec.token not in plans:
            missing += 1
            continue
        raster = boundary_raster(local_boundaries(dataroot, rec))
        rows.append(frame_rates(np.asarray(plans[rec.token], float)[:STEPS], np.asarray(rec.ego_future, float)[:STEPS],
                                raster))
    rate = {h: (100.0 * float(np.mean([r[h] for r in rows])) if rows else None) for h in HORIZON_STEPS}
    rate["avg"] = float(np.mean([rate[h] for h in HORIZON_STEPS])) if rows else None
    return {"protocol": LABEL, "reference": REFERENCE, "frame": "ego (rear axle)", "curb_collision": rate,
            "num_samples": len(rows), "num_skipped": skipped, "num_missing": missing}
