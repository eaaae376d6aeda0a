"""SparseDrive's motion protocol on hand-made records, expected values derived by hand from its rules
(docs/protocols.md): a matched agent without a future, recall interpolation with min recall 0.1, a
motorcycle at 45 m, EPA over all GT."""
import numpy as np
import pytest

from rctad.config import DETECTION_CLASSES
from rctad.data.records import Boxes, SampleRecord
from rctad.evaluation.motion import AgentPrediction, evaluate_motion
from rctad.evaluation.protocols import motion_sparsedrive as MS

CAR, MOTO = DETECTION_CLASSES.index("car"), DETECTION_CLASSES.index("motorcycle")


def record(token, centers, labels, has_future):
    n = len(centers)
    c = np.zeros((n, 3))
    c[:, :2] = centers
    fut = c[:, None, :2] + np.stack([np.arange(1, 13.0), np.zeros(12)], axis=1)[None]  # 1 m per step along +x
    boxes = Boxes(c, np.tile([2.0, 4.0, 1.5], (n, 1)), np.zeros(n), np.zeros((n, 2)), np.asarray(labels),
                  [f"{token}{k}" for k in range(n)], np.full(n, 5), [""] * n)
    return SampleRecord(
        token=token, scene_token="s", scene_name="scene-0001", index_in_scene=0, timestamp=0,
        location="boston-seaport", cam_paths=[""] * 6, intrinsics=np.zeros((6, 3, 3)),
        cam_to_ego=np.tile(np.eye(4), (6, 1, 1)), image_hw=(8, 8), ego_to_global=np.eye(4), boxes=boxes,
        agent_future=fut, agent_future_mask=np.repeat(np.asarray(has_future, bool)[:, None], 12, axis=1),
        ego_future=np.zeros((6, 2)), ego_future_mask=np.ones(6, bool), ego_history=np.zeros((3, 2)),
        ego_history_mask=np.zeros(3, bool), command=2)


def pred(rec, i, score, error=0.0, label="car"):
    traj = rec.agent_future[i] + [0.0, error]
    return AgentPrediction(rec.boxes.center[i, :2], score, label, np.repeat(traj[None], 6, axis=0))


def test_matched_agent_without_future_scores_zero_and_errors_are_recall_interpolated():
    rec = record("a", [[10.0, 0.0], [20.0, 5.0]], [CAR, CAR], has_future=[True, False])
    out = MS.evaluate([rec], {"a": [pred(rec, 0, 0.9, error=1.0), pred(rec, 1, 0.5)]})["car"]
    # matches in score order: 1 m error (recall 0.5), then 0 m for the GT without a future (recall 1.0).
    # cummean 1, 0.5 resampled at recall r: 1 up to r = 0.5, then 1.5 - r; calc_tp averages r = 0.11..1.00
    expected = (40 * 1.0 + sum(1.5 - i / 100 for i in range(51, 101))) / 90
    assert out["minADE"] == pytest.approx(expected) and out["minFDE"] == pytest.approx(expected)
    assert out["MR"] == pytest.approx(0.0)
    assert out["num_tp"] == 2 and out["num_fp"] == 0 and out["num_gt"] == 2
    assert out["EPA"] == pytest.approx(0.5)  # the future-less GT cannot hit but stays in the denominator
    plain = evaluate_motion([rec], {"a": [pred(rec, 0, 0.9, error=1.0), pred(rec, 1, 0.5)]}).groups["car"]
    assert plain.minADE == pytest.approx(1.0) and plain.EPA == pytest.approx(1.0)  # ours, for contrast


def test_motorcycle_at_45_m_counts_as_car_range():
    rec = record("a", [[45.0, 0.0]], [MOTO], has_future=[True])
    out = MS.evaluate([rec], {"a": [pred(rec, 0, 0.8, error=3.0, label="motorcycle")]})["car"]
    assert out["num_gt"] == 1 and out["num_tp"] == 1
    assert out["minADE"] == pytest.approx(3.0) and out["MR"] == pytest.approx(1.0) and out["EPA"] == pytest.approx(0.0)
    assert evaluate_motion([rec], {"a": []}).groups["car"].num_gt == 0  # ours: 40 m for motorcycles


def test_false_positive_penalises_epa_and_no_match_gives_none():
    rec = record("a", [[10.0, 0.0]], [CAR], has_future=[True])
    far = AgentPrediction(np.array([30.0, 0.0]), 0.95, "car", np.zeros((6, 12, 2)))
    out = MS.evaluate([rec], {"a": [far, pred(rec, 0, 0.6)]})["car"]
    assert out["num_fp"] == 1 and out["EPA"] == pytest.approx((1 - 0.5) / 1)
    assert out["minADE"] == pytest.approx(0.0)
    none = MS.evaluate([rec], {"a": [far]})["car"]
    assert none["minADE"] is None and none["EPA"] is None  # the reference raises here
    assert MS.evaluate([rec], {})["pedestrian"]["num_gt"] == 0


def test_ties_take_the_later_prediction_first():
    rec = record("a", [[10.0, 0.0]], [CAR], has_future=[True])
    first, second = pred(rec, 0, 0.7, error=1.0), pred(rec, 0, 0.7, error=0.0)
    out = MS.evaluate([rec], {"a": [first, second]})["car"]
    assert out["minADE"] == pytest.approx(0.0) and out["num_fp"] == 1  # the second (later) one matched
