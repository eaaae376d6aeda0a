"""The shared rules of the reference planning protocols pinned by hand-computed cases (issue 21): the
lidar lever arm turned by the plan's heading, the masked L2 of UniAD / SparseDrive, both reductions,
the result block. Needs no conftest (benchmarks/mutation.py runs it with --noconftest)."""
from __future__ import annotations

import numpy as np
import pytest

from rctad.evaluation.protocols import common as C


def lidar(x=0.943, y=0.1, z=1.8):
    """lidar_to_ego: the lidar on the car at (x, y, z), axes as the ego's."""
    t = np.eye(4)
    t[:3, 3] = [x, y, z]
    return t


def test_constants():
    assert C.HORIZON_STEPS == {"1s": 2, "2s": 4, "3s": 6} and C.STEPS == 6


def test_lever_arm_turns_with_the_heading():
    static = C.ego_plan_to_lidar(np.array([[0.0, 0.0], [0.1, 0.0]]), lidar())  # static: arm along +x
    assert static == pytest.approx(np.array([[0.0, 0.0], [0.1, 0.0]]))  # the lidar origin moves with the car
    left = C.ego_plan_to_lidar(np.array([[0.0, 2.0], [0.0, 4.0]]), lidar())  # heading +y (90 deg)
    # origin = waypoint + R(90) (0.943, 0.1) = waypoint + (-0.1, 0.943); minus the lidar's own (0.943, 0.1)
    assert left == pytest.approx(np.array([[-0.1 - 0.943, 2.0 + 0.943 - 0.1], [-0.1 - 0.943, 4.0 + 0.943 - 0.1]]))
    rot = lidar()
    rot[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # lidar x axis = ego +y
    got = C.ego_plan_to_lidar(np.array([[0.0, 0.0], [0.2, 0.0]]), rot)
    assert got == pytest.approx(np.array([[0.0, 0.0], [0.0, -0.2]]), abs=1e-12)
    assert C.plan_in_lidar([[1.0, 2.0]], "lidar", rot).tolist() == [[1.0, 2.0]]
    assert C.plan_in_lidar([[0.0, 0.0], [0.2, 0.0]], "ego", rot) == pytest.approx(got)


def test_masked_l2_and_reductions():
    plan = np.array([[3.0, 4.0], [1.0, 1.0], [0.0, 2.0]])
    gt = np.zeros((3, 2))
    assert C.l2_masked(plan, gt, [1, 0, 1]).tolist() == [5.0, 0.0, 2.0]
    steps = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    assert C.averaged(steps) == {"1s": 1.5, "2s": 2.5, "3s": 3.5, "avg": 2.5}
    assert C.at_step(steps) == {"1s": 2.0, "2s": 4.0, "3s": 6.0, "avg": 4.0}
    assert C.mean_rows([np.ones(6), 3 * np.ones(6)], scale=100.0).tolist() == [200.0] * 6
    assert np.isnan(C.mean_rows([], steps=4)).all() and len(C.mean_rows([], steps=4)) == 4


def test_result_block():
    steps = np.array([1.0, 2.0, 3.0, 4.0, 5.0, np.nan])
    p = C.ProtocolPlanning("vad", "VAD", "ref.py", steps, steps * 10, "averaged", 3, 1, 2, collision_rule="r")
    d = p.to_dict()
    assert d["L2"]["2s"] == 2.5 and d["collision"]["1s"] == 15.0 and d["per_step"]["L2"][-1] is None
    assert (d["num_samples"], d["num_skipped"], d["num_missing"], d["frame"]) == (3, 1, 2, "LIDAR_TOP")
    assert (d["protocol"], d["reference"], d["reduction"], d["collision_rule"]) == ("VAD", "ref.py", "averaged", "r")
    u = C.ProtocolPlanning("uniad", "U", "r", steps, steps, "at_step", 1, 0, 0).to_dict()
    assert u["L2"]["2s"] == 4.0
    none = C.ProtocolPlanning("vad", "V", "r", steps, steps, "averaged", 0, 0, 0).to_dict()
    assert none["L2"] == {"1s": None, "2s": None, "3s": None, "avg": None}


def test_lidar_height_matters_under_a_tilted_lidar_and_rows_average_unscaled():
    """A lidar pitched by 90 deg about the ego y axis (R = rotation about y; lidar z = ego x): an origin at the
    lidar's own height gives p - t = (x, 0, 0), which is lidar (0, 0, x), so (0, 0) in lidar xy; any other
    height would leak into the lidar x."""
    t = lidar(x=0.0, y=0.0, z=1.8)
    t[:3, :3] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]
    got = C.ego_plan_to_lidar(np.array([[0.0, 0.0], [0.1, 0.0]]), t)  # static: no heading turn
    assert got == pytest.approx(np.zeros((2, 2)), abs=1e-12)
    assert C.mean_rows([np.full(6, 2.0), np.full(6, 4.0)]).tolist() == [3.0] * 6  # scale 1 by default
