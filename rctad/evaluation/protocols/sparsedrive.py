"""SparseDrive's open-loop planning metric, after `projects/mmdet3d_plugin/datasets/evaluation/planning/
planning_eval.py` (swc-17/SparseDrive): `planning_eval`, `PlanningMetric`, `get_yaw`, `check_collision`.

Rules, each as the reference applies it:
* Frame: the current LIDAR_TOP frame (x right, y forward); GT = future lidar origins (`gt_ego_fut_trajs`
  cumulated).
* A sample whose 6 future steps are not all valid is not counted (`if not sdc_planning_mask.all()`).
* L2 per step: sqrt of the masked squared error (`compute_L2`); per-step sums / counted samples.
* Ego box 4.084 m long, 1.85 m wide; yaw from `get_yaw`: pi/2 (lidar +y) at every step when the
  trajectory moves < 0.5 m first to last, else central differences with the origin prepended and a
  backward difference at the last step; box centre 0.5 m ahead of the waypoint along that yaw
  (`check_collision(center_offset=0.5)`). A step collides when the ego polygon intersects (shapely) the
  footprint of any `fut_boxes` box of that future sample; obstacles are the future sample's
  annotations of every category with lidar points > 0, moved into the current lidar frame.
* `obj_box_col`: a predicted collision counts only at steps where the GT trajectory does not collide.
* Reduction: the value at t is the mean of the per-step values of steps 1..2t; "avg" the mean of the
  1 s / 2 s / 3 s values (`planning_eval`'s `new_values` and `avg_indices`). Collision in percent.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np
from shapely.geometry import Polygon

from rctad.evaluation.protocols.common import STEPS, ProtocolPlanning, mean_rows
from rctad.evaluation.protocols.driver import PlanEntry, score_complete_samples
from rctad.evaluation.protocols.raster import EGO_LENGTH, EGO_OFFSET, EGO_WIDTH, box_corners
from rctad.evaluation.protocols.scene import ProtocolSample, ProtocolScene, to_frame, yaw_in_frame

REFERENCE = "SparseDrive planning_eval.py: planning_eval / PlanningMetric (obj_box_col)"
LABEL = "SparseDrive (lidar frame, averaged over steps 1..2t, box-polygon collision, all-category obstacles)"


def get_yaw(traj: np.ndarray) -> np.ndarray:
    """(T, 2) lidar-frame waypoints -> (T,) yaw, SparseDrive's `get_yaw` (module doc)."""
    traj = np.asarray(traj, dtype=np.float64)
    if np.linalg.norm(traj[-1] - traj[0]) < 0.5:
        return np.full(len(traj), np.pi / 2)
    cat = np.concatenate([np.zeros((1, 2)), traj], axis=0)  # (T + 1, 2)
    yaw = np.zeros(len(traj) + 1)
    yaw[1:-1] = np.arctan2(cat[2:, 1] - cat[:-2, 1], cat[2:, 0] - cat[:-2, 0])
    yaw[-1] = np.arctan2(cat[-1, 1] - cat[-2, 1], cat[-1, 0] - cat[-2, 0])
    return yaw[1:]


def obstacles(future: ProtocolSample | None, current: ProtocolSample) -> list[Polygon]:
    """Footprints of the future sample's annotations (any category, lidar points > 0), current lidar frame."""
    if future is None:
        return []
    out = []
    for a in future.annotations:
        if a.num_lidar_pts > 0:
            c = to_frame(a.center, current.lidar_to_global)[0]
            out.append(Polygon(box_corners(c, a.wlh[1], a.wlh[0], yaw_in_frame(a.yaw, current.lidar_to_global))))
    return out


def collisions(traj: np.ndarray, boxes: list[list[Polygon]]) -> np.ndarray:
    """(T, 2) waypoints, T obstacle lists -> (T,) bool (`evaluate_single_coll`)."""
    yaw = get_yaw(traj)
    out = np.zeros(len(traj), dtype=bool)
    for t, ((x, y), a) in enumerate(zip(traj, yaw)):
        centre = (x + EGO_OFFSET * np.cos(a), y + EGO_OFFSET * np.sin(a))
        ego = Polygon(box_corners(centre, EGO_LENGTH, EGO_WIDTH, a))
        out[t] = any(ego.intersects(p) for p in boxes[t])
    return out


def evaluate(scenes: Mapping[str, ProtocolScene], plans: Mapping[str, PlanEntry]) -> ProtocolPlanning:
    def collides(v, traj):
        return collisions(traj, [obstacles(v.scene.future(v.index, t), v.sample) for t in range(1, STEPS + 1)])
    l2s, cols, skipped, missing = score_complete_samples(scenes, plans, collides)
    return ProtocolPlanning("sparsedrive", LABEL, REFERENCE, mean_rows(l2s), mean_rows(cols, scale=100.0),
                           "averaged", len(l2s), skipped, missing,
                           collision_rule="ego box polygon (yaw from the trajectory, +0.5 m) vs GT box polygons")
