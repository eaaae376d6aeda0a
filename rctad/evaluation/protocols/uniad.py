"""UniAD's open-loop planning metric, after OpenDriveLab/UniAD `projects/mmdet3d_plugin/uniad/dense_heads/
planning_head_plugin/planning_metrics.py` (`PlanningMetric`), its test loop `uniad/apis/test.py`
(`custom_multi_gpu_test`) and the occupancy labels of `datasets/pipelines/occflow_label.py`
(`GenerateOccFlowLabels(only_vehicle=True, filter_invisible=False)` in `stage2_e2e/base_e2e.py`).

Rules, each as the reference applies it:
* Frame: the current LIDAR_TOP frame; GT = future lidar origins with their mask (`sdc_planning_mask`).
* Every sample counts (`total += len(trajs)` for each test sample): a masked step (past the end of the
  scene) adds zero error but stays in the denominator.
* L2 per step: sqrt of the masked squared error; per-step sums / all samples. Reported at t: the per-step
  value at step 2t (the 1.0 s / 2.0 s / 3.0 s columns); "avg" the mean of the three.
* Collision (`obj_box_col`): the ego's 32 cells (raster "uniad": row = y, column = x) on the occupancy of
  future sample t: its annotations of the vehicle classes (car, bus, construction_vehicle, bicycle,
  motorcycle, truck, trailer) with lidar points > 0, in the current lidar frame, no range filter; a future
  step past the end of the scene is all `ignore_index` (255), so the GT trajectory collides there and the
  step is never counted. A predicted collision counts only where the GT trajectory does not collide.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np

from rctad.evaluation.protocols.common import STEPS, ProtocolPlanning, l2_masked, mean_rows
from rctad.evaluation.protocols.driver import PlanEntry, samples
from rctad.evaluation.protocols.raster import SIZE, box_corners, ego_collides, fill_box
from rctad.evaluation.protocols.scene import ProtocolScene, to_frame, yaw_in_frame

REFERENCE = "UniAD planning_metrics.py: PlanningMetric (obj_box_col) in apis/test.py custom_multi_gpu_test"
LABEL = "UniAD (lidar frame, value at step 2t, every sample, occupancy-grid collision)"
VEHICLES = frozenset(("car", "bus", "construction_vehicle", "bicycle", "motorcycle", "truck", "trailer"))
IGNORE = 255.0


def occupancy(scene: ProtocolScene, k: int) -> np.ndarray:
    """(6, 200, 200) UniAD segmentation of sample k's future samples 1..6 (255 past the scene end)."""
    cur = scene.samples[k]
    grid = np.zeros((STEPS, SIZE, SIZE))
    for t in range(1, STEPS + 1):
        fut = scene.future(k, t)
        if fut is None:
            grid[t - 1] = IGNORE
            continue
        for a in fut.annotations:
            if a.detection_name in VEHICLES and a.num_lidar_pts > 0:
                c = to_frame(a.center, cur.lidar_to_global)[0]
                corners = box_corners(c, a.wlh[1], a.wlh[0], yaw_in_frame(a.yaw, cur.lidar_to_global))
                fill_box(grid[t - 1], corners, "uniad")
    return grid


def evaluate(scenes: Mapping[str, ProtocolScene], plans: Mapping[str, PlanEntry]) -> ProtocolPlanning:
    l2s, cols, missing = [], [], 0
    for v in samples(scenes, plans):
        if v.plan is None:
            missing += 1
            continue
        occ = occupancy(v.scene, v.index)
        l2s.append(l2_masked(v.plan, v.gt, v.gt_mask))
        cols.append(ego_collides(v.plan, occ, "uniad") & ~ego_collides(v.gt, occ, "uniad"))
    return ProtocolPlanning("uniad", LABEL, REFERENCE, mean_rows(l2s), mean_rows(cols, scale=100.0), "at_step",
                           len(l2s), 0, missing,
                           collision_rule="32 axis-aligned ego cells on a 200x200 0.5 m occupancy grid (UniAD orientation)")
