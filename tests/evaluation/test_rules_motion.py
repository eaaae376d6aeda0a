"""The motion rules pinned by hand-computed cases (issue 21): the documented constants and groups, the
score and range filters on both sides, the 2 m match and miss thresholds (strict), min over modes of
ADE / FDE / max error with a trajectory that strays mid-way, EPA with an FP before a TP, agents without
a future, and sample-order invariance. Needs no conftest (benchmarks/mutation.py runs it with
--noconftest)."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from rctad.config import DETECTION_CLASSES
from rctad.evaluation import motion as M

T = 12


def test_documented_constants():
    assert (M.SCORE_THRESHOLD, M.MATCH_DISTANCE, M.MISS_THRESHOLD, M.EPA_FDE_THRESHOLD) == (0.2, 2.0, 2.0, 2.0)
    assert M.MOTION_GROUPS == {"car": ("car", "truck", "construction_vehicle", "bus", "trailer", "motorcycle",
                                       "bicycle"), "pedestrian": ("pedestrian",)}
    assert M.CLASS_RANGE == {"car": 50.0, "truck": 50.0, "bus": 50.0, "trailer": 50.0, "construction_vehicle": 50.0,
                             "pedestrian": 40.0, "motorcycle": 40.0, "bicycle": 40.0, "traffic_cone": 30.0,
                             "barrier": 30.0}


def test_names_groups_and_range():
    assert M.class_name(8) == "pedestrian" and M.class_name("bus") == "bus" and M.class_name(np.int64(0)) == "car"
    assert M.group_of("bicycle") == "car" and M.group_of("pedestrian") == "pedestrian" and M.group_of("barrier") is None
    assert M.in_class_range([49.99, 0.0], "car") and not M.in_class_range([30.0, 40.0], "car")  # 50 m: out
    assert M.in_class_range([0.0, 39.9, 7.0], "bicycle") and not M.in_class_range([40.0, 0.0], "bicycle")
    assert not M.in_class_range([0.0, 0.0], "unknown")


def test_displacement_errors_min_over_modes():
    gt = np.zeros((4, 2))
    straight = np.zeros((4, 2)) + [0.0, 1.0]  # 1 m off everywhere
    strays = np.array([[0.0, 0.0], [0.0, 3.0], [0.0, 0.0], [0.0, 0.0]])  # 3 m off at step 2 only
    ade, fde, miss = M.displacement_errors(np.stack([straight, strays]), gt, np.ones(4, bool))
    assert (ade, fde, miss) == (0.75, 0.0, False)  # ADE from `strays`, FDE from `strays`, max: `straight` 1 m
    ade, fde, miss = M.displacement_errors(strays[None], gt, np.ones(4, bool))
    assert miss and ade == 0.75
    mask = np.array([True, False, True, False])  # steps 1 and 3 only; the last annotated is step 3
    assert M.displacement_errors(strays[None], gt, mask) == (0.0, 0.0, False)
    assert M.displacement_errors(strays[None], gt, np.zeros(4, bool)) is None
    exactly = np.zeros((1, 4, 2)) + [2.0, 0.0]
    assert M.displacement_errors(exactly, gt, np.ones(4, bool))[2] is False  # 2.0 m is not a miss
    assert M.displacement_errors(exactly + [1e-9, 0], gt, np.ones(4, bool))[2] is True


def test_final_step_error():
    gt = np.zeros((14, 2))
    pred = np.zeros((2, 14, 2))
    pred[0, :, 0] = np.arange(14)
    pred[1, :, 0] = 2 * np.arange(14)
    assert M.final_step_error(pred, gt, np.ones(14, bool)) == 11.0  # step 12 (index 11), not 14
    mask = np.ones(14, bool)
    mask[5:] = False
    assert M.final_step_error(pred, gt, mask) == 4.0
    assert M.final_step_error(pred, gt, np.zeros(14, bool)) == float("inf")
    assert M.final_step_error(pred, gt, mask, final_step=3) == 2.0


class Boxes(SimpleNamespace):
    def __len__(self):
        return len(self.label)


def record(token, agents, futures=None, masks=None):
    """agents: (x, y, class, num_pts); GT futures stand still at the centre unless given."""
    n = len(agents)
    b = Boxes(center=np.array([[x, y, 0.0] for x, y, _, _ in agents]).reshape(n, 3),
              label=np.array([DETECTION_CLASSES.index(c) for _, _, c, _ in agents], dtype=np.int64),
              num_pts=np.array([p for *_, p in agents]))
    fut = np.stack([np.tile(b.center[i, :2], (T, 1)) for i in range(n)]) if futures is None else futures
    mask = np.ones((n, T), bool) if masks is None else masks
    return SimpleNamespace(token=token, boxes=b, agent_future=fut, agent_future_mask=mask)


def agent(x, y, score, label="car", offset=0.0):
    traj = np.tile([x + offset, y], (6, T, 1)).astype(float)
    return M.AgentPrediction(np.array([x, y], float), score, label, traj)


def test_match_threshold_strict_and_filters():
    rec = record("a", [(10.0, 0.0, "car", 5), (20.0, 0.0, "car", 0), (10.0, 5.0, "pedestrian", 3)])
    preds = {"a": [agent(11.99, 0.0, 0.9), agent(20.0, 0.0, 0.8), agent(10.0, 5.0, 0.19, "pedestrian")]}
    car = M.evaluate_motion([rec], preds).groups["car"]
    assert (car.num_gt, car.num_tp, car.num_fp) == (1, 1, 1)  # the 0-point GT is not evaluated
    ped = M.evaluate_motion([rec], preds).groups["pedestrian"]
    assert (ped.num_gt, ped.num_tp, ped.num_fp, ped.minADE, ped.EPA) == (1, 0, 0, None, 0.0)
    at_two = M.evaluate_motion([rec], {"a": [agent(12.0, 0.0, 0.9)]}).groups["car"]
    assert (at_two.num_tp, at_two.num_fp) == (0, 1)  # 2.0 m: not a match
    kept = M.evaluate_motion([rec], {"a": [agent(10.0, 5.0, 0.2, "pedestrian")]}).groups["pedestrian"]
    assert kept.num_tp == 1  # score 0.2 is kept
    far = record("b", [(45.0, 0.0, "pedestrian", 3)])
    res = M.evaluate_motion([far], {"b": [agent(45.0, 0.0, 0.9, "pedestrian")]}).groups["pedestrian"]
    assert (res.num_gt, res.num_fp) == (0, 0) and res.EPA is None  # beyond 40 m both sides


def test_errors_epa_with_an_fp_before_a_tp():
    # two cars; predictions by score: an FP (no GT near), a TP 1 m off (offset), a TP 3 m off at the end
    recs = [record("a", [(10.0, 0.0, "car", 5), (0.0, 10.0, "car", 5)])]
    preds = {"a": [agent(30.0, 30.0, 0.95), agent(10.0, 0.0, 0.9, offset=1.0), agent(0.0, 10.0, 0.5, offset=3.0)]}
    r = M.evaluate_motion(recs, preds).groups["car"]
    assert (r.num_gt, r.num_tp, r.num_fp) == (2, 2, 1)
    assert (r.minADE, r.minFDE, r.MR) == (2.0, 2.0, 0.5)
    assert r.EPA == pytest.approx((1 - 0.5 * 1) / 2)  # one hit (1 m < 2 m), one FP
    d = M.evaluate_motion(recs, preds).to_dict()
    assert d["protocol"] == M.PROTOCOL and d["car"]["EPA"] == r.EPA and d["pedestrian"]["num_gt"] == 0


def test_greedy_order_takes_the_nearest_free_gt():
    # two GT 1.5 m apart; the higher score takes the nearer GT, the other prediction the remaining one
    rec = record("a", [(10.0, 0.0, "car", 5), (11.5, 0.0, "car", 5)])
    preds = {"a": [agent(11.0, 0.0, 0.4), agent(11.4, 0.0, 0.9)]}
    r = M.evaluate_motion([rec], preds).groups["car"]
    assert (r.num_tp, r.num_fp) == (2, 0)
    assert r.minADE == pytest.approx((0.1 + 1.0) / 2)  # 0.9 -> GT at 11.5 (0.1 m); 0.4 -> GT at 10 (1 m)
    assert r.EPA == 1.0


def test_agents_without_a_future_match_but_do_not_count():
    masks = np.ones((2, T), bool)
    masks[1] = False
    rec = record("a", [(10.0, 0.0, "car", 5), (0.0, 10.0, "car", 5)], masks=masks)
    r = M.evaluate_motion([rec], {"a": [agent(10.0, 0.0, 0.9), agent(0.0, 10.0, 0.8)]}).groups["car"]
    assert (r.num_gt, r.num_tp, r.num_fp, r.EPA, r.minADE) == (1, 2, 0, 1.0, 0.0)


def test_sample_order_does_not_matter_and_missing_entries_count_gt():
    recs = [record("a", [(10.0, 0.0, "car", 5)]), record("b", [(5.0, 5.0, "car", 5)]), record("c", [(1.0, 1.0, "car", 5)])]
    preds = {"a": [agent(10.5, 0.0, 0.5, offset=2.5)], "b": [agent(5.0, 5.0, 0.5, offset=0.5)]}
    one = M.evaluate_motion(recs, preds).groups["car"].to_dict()
    two = M.evaluate_motion(recs[::-1], preds).groups["car"].to_dict()
    assert one == two and one["num_gt"] == 3 and one["MR"] == 0.5


def test_agents_from_json():
    got = M.agents_from_json([{"center": [1, 2, 3], "score": "0.5", "label": 8, "trajectories": [[[0, 0]]]}])
    assert got[0].label == "pedestrian" and got[0].center.tolist() == [1, 2] and got[0].trajectories.shape == (1, 1, 2)
    with pytest.raises(ValueError, match=r"\[K\]\[T\]\[2\]"):
        M.agents_from_json([{"center": [0, 0], "score": 1, "label": "car", "trajectories": [[0, 0]]}])


def test_one_lidar_point_counts_and_a_distance_tie_takes_the_first_gt():
    rec = record("a", [(10.0, 0.0, "car", 1)])  # a single point: evaluated
    assert M.evaluate_motion([rec], {}).groups["car"].num_gt == 1
    # GT 0 and GT 1 both 1 m from the prediction: the first (record order) is taken
    tie = record("b", [(9.0, 0.0, "car", 5), (11.0, 0.0, "car", 5)])
    pred = M.AgentPrediction(np.array([10.0, 0.0]), 0.9, "car", np.tile([9.0, 0.0], (6, T, 1)))
    r = M.evaluate_motion([tie], {"b": [pred]}).groups["car"]
    assert (r.num_tp, r.minADE) == (1, 0.0)
