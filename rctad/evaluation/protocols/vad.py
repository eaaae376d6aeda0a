"""VAD's open-loop planning metric (the ST-P3 definition), after hustvl/VAD
`projects/mmdet3d_plugin/VAD/planner/metric_stp3.py` (`PlanningMetric`: `get_birds_eye_view_label`,
`_get_poly_region_in_image`, `evaluate_single_coll`, `evaluate_coll`, `compute_L2`) and
`VAD.compute_planner_metric_stp3`, with the test pipeline of `projects/configs/VAD/VAD_base_e2e.py`.

Rules, each as the reference applies it:
* Frame: the current LIDAR_TOP frame; GT = future lidar origins. A sample counts only when its 6 future
  steps are valid (`fut_valid_flag`).
* L2 at t: the mean over steps 1..2t of the per-step distance (`compute_L2` on `[:cur_time]`), averaged
  over the counted samples; "avg" the mean of 1 s / 2 s / 3 s.
* Collision at t: the mean over steps 1..2t of `obj_box_col` (the ego's 32 grid cells, rows and columns
  as rctad.evaluation.protocols.raster "vad"), a step counted only where the GT trajectory does not
  collide; in percent.
* Occupancy of future step t: the *current* sample's GT agents, each moved to its annotation t steps
  ahead (VAD's `gt_agent_fut_trajs` / `fut_yaw`, which follow the instance), with its current size,
  filled where its category index is in human {2..8} or vehicle {14..23} (`category_index`). The index
  is the category's position in the dataroot's category.json (the converter's `cat2idx`), so with the
  23-entry nuScenes table (and ours) it keeps child / worker / police pedestrians, barriers and the
  vehicles bus..truck, and leaves out adult pedestrians, bicycles and traffic cones (docs/protocols.md).
  GT agents: the 10 detection classes
  (`CustomObjectNameFilter`), lidar points > 0 (`use_valid_flag` unset at test), centre inside
  x in (-15, 15), y in (-30, 30) of the lidar frame (`CustomObjectRangeFilter`, point_cloud_range).
"""
from __future__ import annotations

from typing import Mapping

import numpy as np

from rctad.evaluation.protocols.common import STEPS, ProtocolPlanning, mean_rows
from rctad.evaluation.protocols.driver import PlanEntry, score_complete_samples
from rctad.evaluation.protocols.raster import SIZE, box_corners, ego_collides, fill_box
from rctad.evaluation.protocols.scene import ProtocolSample, ProtocolScene, to_frame, yaw_in_frame

REFERENCE = "VAD metric_stp3.py: PlanningMetric / VAD.compute_planner_metric_stp3 (plan_obj_box_col)"
LABEL = "VAD / ST-P3 (lidar frame, averaged over steps 1..2t, occupancy-grid collision)"
HUMAN = frozenset(range(2, 9))
VEHICLE = frozenset(range(14, 24))
RANGE_X, RANGE_Y = 15.0, 30.0


def gt_agents(sample: ProtocolSample) -> list:
    """The current sample's annotations that VAD's test pipeline keeps and its metric rasterises."""
    out = []
    for a in sample.annotations:
        if a.detection_name is None or a.num_lidar_pts <= 0:
            continue
        x, y = to_frame(a.center, sample.lidar_to_global)[0]
        if -RANGE_X < x < RANGE_X and -RANGE_Y < y < RANGE_Y and a.category_index in HUMAN | VEHICLE:
            out.append(a)
    return out


def occupancy(scene: ProtocolScene, k: int) -> np.ndarray:
    """(6, 200, 200) VAD occupancy (vehicle or human) of sample k's future steps."""
    cur = scene.samples[k]
    grid = np.zeros((STEPS, SIZE, SIZE))
    for a in gt_agents(cur):
        for t in range(1, STEPS + 1):
            fut = scene.future(k, t)
            match = None if fut is None else fut.annotation_of(a.instance)
            if match is None:
                continue
            c = to_frame(match.center, cur.lidar_to_global)[0]
            fill_box(grid[t - 1], box_corners(c, a.wlh[1], a.wlh[0], yaw_in_frame(match.yaw, cur.lidar_to_global)),
                     "vad")
    return grid


def evaluate(scenes: Mapping[str, ProtocolScene], plans: Mapping[str, PlanEntry]) -> ProtocolPlanning:
    def collides(v, traj):
        return ego_collides(traj, occupancy(v.scene, v.index), "vad")
    l2s, cols, skipped, missing = score_complete_samples(scenes, plans, collides)
    return ProtocolPlanning("vad", LABEL, REFERENCE, mean_rows(l2s), mean_rows(cols, scale=100.0), "averaged",
                           len(l2s), skipped, missing,
                           collision_rule="32 axis-aligned ego cells on a 200x200 0.5 m occupancy grid (VAD orientation)")
