"""Motion metrics (Table II) against hand-computed cases: minADE / minFDE / MR over masked steps,
greedy matching by score, grouping, score and range filters, EPA with its false-positive penalty."""
import numpy as np
import pytest

from rctad.config import DETECTION_CLASSES
from rctad.data.records import Boxes, SampleRecord
from rctad.evaluation.motion import AgentPrediction, agents_from_json, displacement_errors, evaluate_motion

CAR, TRUCK, PED = (DETECTION_CLASSES.index(c) for c in ("car", "truck", "pedestrian"))


def make_record(token, centers, labels, futures=None, masks=None, num_pts=None):
    n = len(centers)
    c = np.zeros((n, 3))
    c[:, :2] = np.asarray(centers, float).reshape(n, 2)
    if futures is None:  # straight along +x at 1 m per step
        futures = c[:, None, :2] + np.stack([np.arange(1, 13.0), np.zeros(12)], axis=1)[None]
    boxes = Boxes(c, np.tile([2.0, 4.0, 1.5], (n, 1)), np.zeros(n), np.zeros((n, 2)),
                  np.asarray(labels, dtype=np.int64), [f"{token}{k}" for k in range(n)],
                  np.full(n, 5, dtype=np.int64) if num_pts is None else np.asarray(num_pts), [""] * n)
    return SampleRecord(
        token=token, scene_token="s", scene_name="scene-0001", index_in_scene=0, timestamp=0,
        location="boston-seaport", cam_paths=[""] * 6, intrinsics=np.zeros((6, 3, 3)),
        cam_to_ego=np.tile(np.eye(4), (6, 1, 1)), image_hw=(8, 8), ego_to_global=np.eye(4), boxes=boxes,
        agent_future=np.asarray(futures, float).reshape(n, 12, 2),
        agent_future_mask=np.ones((n, 12), bool) if masks is None else np.asarray(masks, bool),
        ego_future=np.zeros((6, 2)), ego_future_mask=np.ones(6, bool), ego_history=np.zeros((3, 2)),
        ego_history_mask=np.zeros(3, bool), command=2)


def gt_predictions(rec):
    return [AgentPrediction(rec.boxes.center[i, :2], 1.0, DETECTION_CLASSES[rec.boxes.label[i]],
                            np.repeat(rec.agent_future[i][None], 6, axis=0)) for i in range(len(rec.boxes))]


def test_gt_as_predictions_is_perfect():
    recs = [make_record("a", [[10, 0], [5, 5], [-8, 2]], [CAR, PED, TRUCK]), make_record("b", [[0, 12]], [PED])]
    d = evaluate_motion(recs, {r.token: gt_predictions(r) for r in recs}).to_dict()
    for group, n in (("car", 2), ("pedestrian", 2)):
        assert d[group]["minADE"] == 0 and d[group]["minFDE"] == 0 and d[group]["MR"] == 0
        assert d[group]["EPA"] == 1.0 and d[group]["num_gt"] == n


def test_hand_computed_errors_filters_and_epa_penalty():
    rec = make_record("a", [[10, 0]], [CAR])
    gt = rec.agent_future[0]
    modes = np.stack([gt + [0, 1.0], gt + [0, 3.0]] + [gt + [0, 9.0]] * 4)  # best mode: 1 m off everywhere
    preds = [AgentPrediction(np.array([10.5, 0.0]), 0.9, "car", modes),
             AgentPrediction(np.array([30.0, 0.0]), 0.8, "truck", modes),      # grouped as car, no GT: FP
             AgentPrediction(np.array([10.0, 0.0]), 0.1, "car", modes),        # below 0.2: dropped
             AgentPrediction(np.array([60.0, 0.0]), 0.95, "car", modes),       # beyond 50 m: dropped
             AgentPrediction(np.array([10.0, 0.0]), 0.9, "pedestrian", modes)]  # other group
    d = evaluate_motion([rec], {"a": preds}).to_dict()
    assert d["car"]["minADE"] == pytest.approx(1.0) and d["car"]["minFDE"] == pytest.approx(1.0)
    assert d["car"]["MR"] == 0.0 and (d["car"]["num_tp"], d["car"]["num_fp"]) == (1, 1)
    assert d["car"]["EPA"] == pytest.approx((1 - 0.5 * 1) / 1)
    assert d["pedestrian"]["num_gt"] == 0 and d["pedestrian"]["EPA"] is None and d["pedestrian"]["num_fp"] == 1


def test_masked_steps_define_ade_fde_and_miss():
    mask = np.zeros((1, 12), bool)
    mask[0, :4] = True
    rec = make_record("a", [[10, 0]], [CAR], masks=mask)
    err = np.concatenate([np.arange(4.0), np.full(8, 100.0)])  # 0, 1, 2, 3 m on the annotated steps
    traj = rec.agent_future[0] + np.stack([np.zeros(12), err], axis=1)
    assert displacement_errors(traj[None], rec.agent_future[0], mask[0]) == pytest.approx((1.5, 3.0, True))
    d = evaluate_motion([rec], {"a": [AgentPrediction(np.array([10.0, 0.0]), 0.5, "car", traj[None])]}).to_dict()
    assert d["car"]["minADE"] == pytest.approx(1.5) and d["car"]["minFDE"] == pytest.approx(3.0)
    assert d["car"]["MR"] == 1.0 and d["car"]["EPA"] == 0.0  # matched, but FDE 3 m >= 2 m: no hit


def test_greedy_matching_goes_by_score_not_distance():
    rec = make_record("a", [[10, 0]], [CAR])
    good = np.repeat(rec.agent_future[0][None], 6, axis=0)
    far_high = AgentPrediction(np.array([11.5, 0.0]), 0.9, "car", good + [0, 1.0])
    near_low = AgentPrediction(np.array([10.0, 0.0]), 0.5, "car", good)
    d = evaluate_motion([rec], {"a": [near_low, far_high]}).to_dict()["car"]
    assert d["minADE"] == pytest.approx(1.0) and d["num_fp"] == 1  # the 1.5 m one took the GT
    assert d["EPA"] == pytest.approx(1 - 0.5)


def test_points_less_gt_is_ignored_and_empty_runs_do_not_crash():
    rec = make_record("a", [[10, 0], [20, 0]], [CAR, CAR], num_pts=[5, 0])
    d = evaluate_motion([rec, make_record("empty", np.zeros((0, 2)), [])], {}).to_dict()
    assert d["car"]["num_gt"] == 1 and d["car"]["EPA"] == 0.0 and d["car"]["minADE"] is None
    d = evaluate_motion([make_record("empty", np.zeros((0, 2)), [])], {}).to_dict()
    assert d["car"]["EPA"] is None and d["pedestrian"]["MR"] is None


def test_agents_from_json_reads_interfaces_format():
    agents = agents_from_json([{"center": [1, 2], "score": 0.5, "label": PED,
                                "trajectories": np.zeros((6, 12, 2)).tolist(), "mode_scores": [1 / 6] * 6}])
    assert agents[0].label == "pedestrian" and agents[0].trajectories.shape == (6, 12, 2)


def test_gt_without_any_future_step_is_neither_hit_nor_false_positive():
    masks = np.ones((2, 12), bool)
    masks[1] = False  # the second car has left the scene: no annotated future
    rec = make_record("a", [[10, 0], [20, 0]], [CAR, CAR], masks=masks)
    d = evaluate_motion([rec], {"a": gt_predictions(rec)}).to_dict()["car"]
    assert (d["num_gt"], d["num_tp"], d["num_fp"]) == (1, 2, 0) and d["EPA"] == 1.0 and d["minADE"] == 0.0
