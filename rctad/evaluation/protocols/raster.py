"""The occupancy grids on which UniAD and VAD test collisions, and the ego footprint's cells.

Both use a 200 x 200 grid of 0.5 m cells over [-50, 50] m in the current lidar frame
(`gen_dx_bx([-50, 50, 0.5], ...)`: dx = 0.5, bx = -49.75). GT boxes are filled with `cv2.fillPoly`
after rounding their corners to cells, `round((p - bx + dx / 2) / dx)`; the ego is a fixed set of 32
cells (the 4.084 m x 1.85 m box, centre 0.5 m ahead of the trajectory point along lidar +y, axis-aligned:
no yaw), `skimage.draw.polygon` of its corners, shifted by the waypoint and truncated to int.
The two references differ in the grid's orientation:
- UniAD (`planning_metrics.PlanningMetric.evaluate_single_coll`, `occflow_label.GenerateOccFlowLabels`):
  row = y, column = x; ego cell (r, c) = int(y / dx + rr), int(x / dx + cc).
- VAD (`metric_stp3.PlanningMetric._get_poly_region_in_image`, `evaluate_single_coll`): the image
  frame (x, -y); ego cell (r, c) = int(200 - (y / dx + rr)), int(x / dx + cc).
Cells outside the grid are clipped onto its border (both references `np.clip` before indexing).
"""
from __future__ import annotations

import numpy as np

DX = 0.5
BX = -50.0 + DX / 2.0          # -49.75, the first cell centre
SIZE = 200                     # cells per side
EGO_LENGTH, EGO_WIDTH, EGO_OFFSET = 4.084, 1.85, 0.5


def ego_cells() -> np.ndarray:
    """(32, 2) integer (rr, cc) offsets: the grid cells strictly inside the ego box's corners after
    `(pts - bx) / dx`, rows along the box length (skimage.draw.polygon of the reference; the corners
    fall between cell centres, so "inside" needs no edge rule)."""
    r_lo, r_hi = (np.array([-EGO_LENGTH / 2, EGO_LENGTH / 2]) + EGO_OFFSET - BX) / DX
    c_lo, c_hi = (np.array([-EGO_WIDTH / 2, EGO_WIDTH / 2]) - BX) / DX
    rows = np.arange(int(np.floor(r_lo)) + 1, int(np.ceil(r_hi)))
    cols = np.arange(int(np.floor(c_lo)) + 1, int(np.ceil(c_hi)))
    rows, cols = rows[(rows > r_lo) & (rows < r_hi)], cols[(cols > c_lo) & (cols < c_hi)]
    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    return np.stack([rr.ravel(), cc.ravel()], axis=1)


def _clip(v: np.ndarray) -> np.ndarray:
    return np.clip(v.astype(np.int32), 0, SIZE - 1)  # astype truncates toward zero, as the references


def ego_collides(traj: np.ndarray, occupancy: np.ndarray, orientation: str) -> np.ndarray:
    """(T, 2) lidar-frame waypoints, (T, 200, 200) occupancy -> (T,) bool: any ego cell occupied."""
    rc = ego_cells()  # (32, 2)
    traj = np.asarray(traj, dtype=np.float64)
    out = np.zeros(len(traj), dtype=bool)
    for t, (x, y) in enumerate(traj):
        if orientation == "uniad":
            r, c = _clip(y / DX + rc[:, 0]), _clip(x / DX + rc[:, 1])
        elif orientation == "vad":
            r, c = _clip(SIZE - (y / DX + rc[:, 0])), _clip(x / DX + rc[:, 1])
        else:
            raise ValueError(f"unknown grid orientation {orientation!r}")
        out[t] = bool(np.any(occupancy[t, r, c]))
    return out


def box_corners(center_xy, length: float, width: float, yaw: float) -> np.ndarray:
    """(4, 2) footprint corners (length along yaw), in the order VAD writes them."""
    x = np.array([length, -length, -length, length]) / 2
    y = np.array([width, width, -width, -width]) / 2
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * x - s * y, s * x + c * y], axis=1) + np.asarray(center_xy, float)


def fill_box(grid: np.ndarray, corners_xy: np.ndarray, orientation: str) -> None:
    """Fill one footprint (4, 2 lidar xy) into a (200, 200) grid in place, the reference's rounding."""
    import cv2
    xy = np.asarray(corners_xy, dtype=np.float64)
    if orientation == "vad":
        xy = xy * np.array([1.0, -1.0])  # lidar2cv_rot = [[1, 0], [0, -1]]
    elif orientation != "uniad":
        raise ValueError(f"unknown grid orientation {orientation!r}")
    cells = np.round((xy - BX + DX / 2.0) / DX).astype(np.int32)  # (4, 2): (column, row) for cv2
    cv2.fillPoly(grid, [cells], 1.0)
