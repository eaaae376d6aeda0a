"""The detection and tracking writers' rules pinned by hand-computed cases (issue 21): the attribute's speed
threshold on both sides (strict, NaN read as 0), the ego-to-global move of centre, rotation and velocity
(rotated, never translated), the 300-box cap by score with stable ties, and the empty-submission result.
The devkit's own scoring is not ours and is covered by tests/evaluation/test_eval_devkit.py. Needs no conftest
(benchmarks/mutation.py runs it with --noconftest)."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from rctad.config import DETECTION_CLASSES
from rctad.evaluation import detection as D


def test_documented_constants():
    assert (D.MAX_BOXES, D.MOVING_SPEED) == (300, 0.2)
    assert D.TP_NAMES == {"trans_err": "mATE", "scale_err": "mASE", "orient_err": "mAOE", "vel_err": "mAVE",
                          "attr_err": "mAAE"}
    assert D.META == {"use_camera": True, "use_lidar": False, "use_radar": False, "use_map": False,
                      "use_external": False}
    assert D.make_submission({"t": []}) == {"meta": D.META, "results": {"t": []}}


@pytest.mark.parametrize("name, moving, still", [
    ("car", "vehicle.moving", "vehicle.parked"), ("construction_vehicle", "vehicle.moving", "vehicle.parked"),
    ("bus", "vehicle.moving", "vehicle.parked"), ("trailer", "vehicle.moving", "vehicle.parked"),
    ("truck", "vehicle.moving", "vehicle.parked"),
    ("pedestrian", "pedestrian.moving", "pedestrian.standing"),
    ("bicycle", "cycle.with_rider", "cycle.without_rider"), ("motorcycle", "cycle.with_rider", "cycle.without_rider"),
    ("barrier", "", ""), ("traffic_cone", "", "")])
def test_attribute_speed_threshold_is_strict(name, moving, still):
    assert D.default_attribute(name, [0.12, 0.16 + 1e-6]) == moving  # just over 0.2 m/s
    assert D.default_attribute(name, [0.12, 0.16]) == still  # exactly 0.2 m/s
    assert D.default_attribute(name, [np.nan, np.nan]) == still


def test_boxes_to_global_moves_centre_rotation_and_velocity():
    pose = np.eye(4)
    pose[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # ego yaw +90 deg in the global frame
    pose[:3, 3] = [100.0, 200.0, 1.0]
    (b,) = D.boxes_to_global(np.array([[2.0, 1.0, 0.5, 1.8, 4.5, 1.6, 0.0, 3.0, 0.0]]), pose)
    assert b["translation"] == pytest.approx([99.0, 202.0, 1.5])
    assert b["size"] == [1.8, 4.5, 1.6]
    assert b["velocity"] == pytest.approx([0.0, 3.0])  # rotated, not translated
    assert np.abs(b["rotation"]) == pytest.approx([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    (c,) = D.boxes_to_global(np.array([[0, 0, 0, 1, 1, 1, np.pi / 2, 0, 0]]), pose)  # yaw adds: 180 deg
    assert np.abs(c["rotation"]) == pytest.approx([0, 0, 0, 1], abs=1e-9)


def test_entries_cap_by_score_with_stable_ties_and_attributes():
    rec = SimpleNamespace(token="tok", ego_to_global=np.eye(4))
    boxes = np.zeros((4, 9))
    boxes[:, 0] = [1, 2, 3, 4]
    boxes[3, 7] = 5.0  # moving
    out = D.detection_entries(rec, boxes, [0.5, 0.9, 0.5, 0.7], [0, 8, 0, 0], max_boxes=3)
    assert [e["translation"][0] for e in out] == [2, 4, 1]  # by score; the tie keeps box 1 before box 3
    assert [e["detection_name"] for e in out] == ["pedestrian", "car", "car"]
    assert [e["attribute_name"] for e in out] == ["pedestrian.standing", "vehicle.moving", "vehicle.parked"]
    assert out[0]["sample_token"] == "tok" and out[0]["detection_score"] == 0.9
    given = D.detection_entries(rec, boxes[:2], [0.1, 0.2], [0, 0], attributes=["a0", "a1"])
    assert [e["attribute_name"] for e in given] == ["a1", "a0"]
    many = D.detection_entries(rec, np.zeros((301, 9)), np.linspace(0, 1, 301), np.zeros(301, int))
    assert len(many) == 300 and min(e["detection_score"] for e in many) > 0


def test_empty_result_is_the_devkit_value_for_no_predictions():
    r = D.empty_result(7, 2, 1, "mini_val")
    assert (r.mAP, r.NDS, r.num_samples, r.num_boxes, r.samples_added_empty, r.samples_dropped) == (0, 0, 7, 0, 2, 1)
    assert r.per_class_AP == {c: 0.0 for c in DETECTION_CLASSES}
    assert r.tp_errors == {"mATE": 1.0, "mASE": 1.0, "mAOE": 1.0, "mAVE": 1.0, "mAAE": 1.0}
    d = r.to_dict()
    assert d["protocol"] == D.PROTOCOL and d["eval_set"] == "mini_val" and "empty submission" in d["scored_by"]
    assert D.DetectionResult(0.5, 0.6, {}, {}, 1, 2, extra={"x": 1}).to_dict()["x"] == 1


def test_tracking_entries_filter_classes_scores_ids_and_cap():
    from rctad.config import TRACKING_CLASSES
    from rctad.evaluation import tracking as TR
    assert (TR.SCORE_THRESHOLD, TR.MAX_BOXES) == (0.2, 500)
    assert set(TRACKING_CLASSES) == {"car", "truck", "bus", "trailer", "motorcycle", "bicycle", "pedestrian"}
    rec = SimpleNamespace(token="tok", ego_to_global=np.eye(4))
    names = ["car", "barrier", "pedestrian", "construction_vehicle", "bus", "car", "car", "truck"]
    labels = [DETECTION_CLASSES.index(n) for n in names]
    scores = [0.9, 0.95, 0.2, 0.8, 0.19999, 0.5, 0.6, 0.7]
    ids = [1, 2, "p", 4, 5, -1, None, 0]
    out = TR.tracking_entries(rec, np.zeros((8, 9)), scores, labels, ids)
    assert [(e["tracking_name"], e["tracking_id"]) for e in out] == [("car", "1"), ("truck", "0"), ("pedestrian", "p")]
    assert out[-1]["tracking_score"] == 0.2 and out[0]["sample_token"] == "tok"
    assert TR.tracking_entries(rec, np.zeros((1, 9)), [0.9], [0], [""]) == []
    many = TR.tracking_entries(rec, np.zeros((501, 9)), np.linspace(0.3, 1, 501), np.zeros(501, int), range(501))
    assert len(many) == 500 and many[-1]["tracking_id"] == "1"
    assert TR.make_submission({})["meta"] == D.META
    r = TR.TrackingResult(0.5, 1.0, 0.4, 3.0, 2, 9, extra={"mota": 0.1}).to_dict()
    assert r["protocol"] == TR.PROTOCOL and r["mota"] == 0.1 and r["IDS"] == 3.0


def test_velocity_is_the_pose_rotation_of_the_ground_velocity_on_a_tilted_pose():
    """A pose with roll (real ego poses have some): velocity = (R @ (vx, vy, 0))[:2], the ego velocity has no
    vertical part; the attribute reads columns 7:9 only (not the yaw in column 6)."""
    a = 0.3
    pose = np.eye(4)
    pose[:3, :3] = [[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]]  # roll by 0.3 rad
    (b,) = D.boxes_to_global(np.array([[0.0, 0.0, 2.0, 1, 1, 1, 0.0, 3.0, 2.0]]), pose)
    assert b["velocity"] == pytest.approx([3.0, 2.0 * np.cos(a)])
    assert b["translation"] == pytest.approx([0.0, -2.0 * np.sin(a), 2.0 * np.cos(a)])
    rec = SimpleNamespace(token="t", ego_to_global=np.eye(4))
    boxes = np.zeros((2, 9))
    boxes[0, 6] = 1.0  # a turned box at rest
    boxes[1, 8] = 0.5  # moving along y only
    out = D.detection_entries(rec, boxes, [0.9, 0.8], [0, 0])
    assert [e["attribute_name"] for e in out] == ["vehicle.parked", "vehicle.moving"]


def test_result_defaults():
    d = D.DetectionResult(0.5, 0.6, {}, {}, 1, 2).to_dict()
    assert (d["samples_added_empty"], d["samples_dropped"], d["scored_by"], d["eval_set"]) == \
        (0, 0, "nuscenes-devkit 1.2.0", "")
    from rctad.evaluation import tracking as TR
    t = TR.TrackingResult(0.5, 1.0, 0.4, 3.0, 2, 9).to_dict()
    assert (t["samples_added_empty"], t["samples_dropped"], t["scored_by"], t["eval_set"]) == \
        (0, 0, "nuscenes-devkit 1.2.0", "")
    assert set(t) == {"protocol", "AMOTA", "AMOTP", "recall", "IDS", "num_samples", "num_boxes",
                      "samples_added_empty", "samples_dropped", "scored_by", "eval_set"}


def test_tracks_are_put_in_scene_token_order_and_stay_defaultdicts():
    from collections import defaultdict

    from rctad.evaluation import tracking as TR
    gt = defaultdict(list, {"s2": [1], "s0": [2], "s1": [3]})
    ev = SimpleNamespace(tracks_gt=gt, tracks_pred={"b": 1, "a": 2})
    TR.in_scene_token_order(ev)
    assert list(ev.tracks_gt) == ["s0", "s1", "s2"] and list(ev.tracks_pred) == ["a", "b"]
    assert isinstance(ev.tracks_gt, defaultdict) and ev.tracks_gt["new"] == []
    assert type(ev.tracks_pred) is dict and ev.tracks_pred == {"a": 2, "b": 1}
