"""Our devkit submission writers and DetectionEval / TrackingEval wrappers on small nuScenes-format sets:
GT written as predictions scores perfectly, empty samples and empty runs are scored, every kind of split
meets the devkit's all-samples check, and saved predictions are re-scored in every task."""
import json
import shutil

import numpy as np
import pytest

from conftest import HANDMADE_VERSION, write_handmade
from rctad.config import DETECTION_CLASSES, MAP_CLASSES, DataConfig
from rctad.data.build import load_records
from rctad.data.nusc import available_splits
from rctad.evaluation import detection, devkit, tracking
from rctad.evaluation.outputs import SamplePrediction
from rctad.evaluation.predictions import write_predictions
from rctad.evaluation.scoring import score_predictions
from rctad.geometry import quat_to_yaw

DATA = DataConfig(bev_hw=(20, 20))


def gt_arrays(rec):
    """A record's evaluable GT boxes as model-style predictions (score 1)."""
    b = rec.boxes
    keep = np.flatnonzero(b.num_pts > 0)
    boxes = np.concatenate([b.center, b.wlh, b.yaw[:, None], np.nan_to_num(b.velocity)], axis=1)[keep]  # (N, 9)
    return keep, boxes, np.ones(len(keep)), b.label[keep]


def gt_submissions(records):
    det, trk = {}, {}
    for rec in records:
        keep, boxes, scores, labels = gt_arrays(rec)
        attrs = [rec.boxes.attribute[i] for i in keep]
        det[rec.token] = detection.detection_entries(rec, boxes, scores, labels, attrs)
        trk[rec.token] = tracking.tracking_entries(rec, boxes, scores, labels, [rec.boxes.instance[i] for i in keep])
    return detection.make_submission(det), tracking.make_submission(trk)


def present_classes(records):
    return {DETECTION_CLASSES[rec.boxes.label[i]] for rec in records for i in range(len(rec.boxes))
            if rec.boxes.num_pts[i] > 0}


@pytest.fixture(scope="module")
def hand_val(handmade_dataroot):
    return load_records(handmade_dataroot, HANDMADE_VERSION, "hand_val", DATA)


def test_writer_moves_boxes_to_the_global_frame():
    pose = np.eye(4)
    pose[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # ego heading +y (yaw 90 deg)
    pose[:3, 3] = [10.0, 5.0, 0.0]
    g = detection.boxes_to_global(np.array([[1.0, 0, 0.5, 2, 4, 1.5, 0.0, 2.0, 0.0]]), pose)[0]
    assert g["translation"] == pytest.approx([10.0, 6.0, 0.5]) and g["size"] == [2.0, 4.0, 1.5]
    assert quat_to_yaw(g["rotation"]) == pytest.approx(np.pi / 2) and g["velocity"] == pytest.approx([0.0, 2.0])


def test_detection_cap_and_tracking_filters(hand_val):
    rec = hand_val[0]
    rng = np.random.default_rng(0)
    scores = rng.random(350)
    ent = detection.detection_entries(rec, np.zeros((350, 9)), scores, np.zeros(350, int))
    assert len(ent) == 300 and min(e["detection_score"] for e in ent) == pytest.approx(np.sort(scores)[-300])
    labels = [DETECTION_CLASSES.index(c) for c in ("car", "barrier", "pedestrian", "car", "truck")]
    trk = tracking.tracking_entries(rec, np.zeros((5, 9)), [0.9, 0.9, 0.1, 0.5, 0.5], labels, [3, 4, 5, -1, 7])
    assert [(e["tracking_name"], e["tracking_id"]) for e in trk] == [("car", "3"), ("truck", "7")]


def test_gt_as_predictions_scores_perfectly_on_present_classes(handmade_dataroot, hand_val):
    det, trk = gt_submissions(hand_val)
    res = detection.evaluate_detection(det, str(handmade_dataroot), HANDMADE_VERSION, "hand_val").to_dict()
    present = present_classes(hand_val)
    assert present and all(res["per_class_AP"][c] == pytest.approx(1.0) for c in present)
    assert res["mAP"] == pytest.approx(len(present) / len(DETECTION_CLASSES))  # absent classes score AP 0
    assert res["scored_by"].startswith("nuscenes-devkit") and res["samples_added_empty"] == 0
    t = tracking.evaluate_tracking(trk, str(handmade_dataroot), HANDMADE_VERSION, "hand_val").to_dict()
    assert t["AMOTA"] >= 0.99 and t["recall"] >= 0.99 and t["IDS"] == 0


def test_a_sample_without_boxes_and_missing_samples_are_scored(handmade_dataroot, hand_val):
    det, _ = gt_submissions(hand_val)
    det["results"][hand_val[0].token] = []
    del det["results"][hand_val[1].token]
    res = detection.evaluate_detection(det, str(handmade_dataroot), HANDMADE_VERSION, "hand_val")
    assert res.samples_added_empty == 1 and 0 < res.mAP < len(present_classes(hand_val)) / 10


def test_empty_runs_are_scored_as_zeros_not_crashed(handmade_dataroot):
    d = detection.evaluate_detection({"results": {}}, str(handmade_dataroot), HANDMADE_VERSION, "hand_val")
    assert (d.mAP, d.NDS, d.num_boxes) == (0.0, 0.0, 0) and set(d.tp_errors.values()) == {1.0}
    assert "empty submission" in d.scored_by and d.samples_added_empty == d.num_samples > 0
    t = tracking.evaluate_tracking({"results": {}}, str(handmade_dataroot), HANDMADE_VERSION, "hand_val")
    assert (t.AMOTA, t.AMOTP, t.recall, t.IDS) == (0.0, 2.0, 0.0, 0.0) and "empty submission" in t.scored_by


def _rename_to_mini(root):
    path = root / "v1.0-mini" / "scene.json"
    scenes = json.loads(path.read_text())
    for s, name in zip(scenes, ("scene-0061", "scene-0103", "scene-0916")):
        s["name"] = name
    path.write_text(json.dumps(scenes))


@pytest.mark.parametrize("case", ["custom", "predefined", "wrong_version", "overridden"])
def test_every_kind_of_split_meets_the_all_samples_check(tmp_path, handmade_dataroot, case):
    if case == "custom":
        root, version, split, view = handmade_dataroot, HANDMADE_VERSION, "hand_train", False
    elif case == "predefined":  # the devkit's hard-coded mini_val scenes, read without any splits.json entry
        root, version, split, view = write_handmade(tmp_path, version="v1.0-mini"), "v1.0-mini", "mini_val", False
        _rename_to_mini(root)
    elif case == "wrong_version":  # a "val" under a version the devkit would refuse for it
        root = write_handmade(tmp_path, splits={"val": ["scene-0002", "scene-0003"]})
        version, split, view = HANDMADE_VERSION, "val", True
    else:  # splits.json redefines a predefined name; the devkit alone would ignore it
        root = write_handmade(tmp_path, version="v1.0-mini", splits={"mini_val": ["scene-0001", "scene-0003"]})
        version, split, view = "v1.0-mini", "mini_val", True
    records = load_records(root, version, split, DATA)
    assert {r.scene_name for r in records} == set(available_splits(root, version)[split])
    with devkit.devkit_split(str(root), version, split) as (ds, _):
        assert ds.via_view == view and set(ds.sample_tokens) == {r.token for r in records}
    det, trk = gt_submissions(records)
    res = detection.evaluate_detection(det, str(root), version, split)
    assert res.num_samples == len(records) and res.per_class_AP["car"] == pytest.approx(1.0)
    assert tracking.evaluate_tracking(trk, str(root), version, split).AMOTA >= 0.99


def gt_sample_predictions(records):
    preds = []
    for k, rec in enumerate(records):
        keep, boxes, scores, labels = gt_arrays(rec)
        motion = np.repeat(rec.agent_future[keep][:, None], 6, axis=1)  # (N, 6, 12, 2)
        lines = [(MAP_CLASSES.index(c), p) for c, ps in rec.polylines.items() for p in ps]
        preds.append(SamplePrediction(
            sample_token=rec.token, scene_name=rec.scene_name, frame_index=k, boxes=boxes, scores=scores,
            labels=labels, track_ids=np.array([rec.boxes.instance[i] for i in keep], dtype=object), motion=motion,
            motion_scores=np.full((len(keep), 6), 1 / 6), command=rec.command, plan=rec.ego_future,
            plans_per_command=np.repeat(rec.ego_future[None], 3, axis=0), seg=rec.seg.astype(np.uint8),
            map_labels=np.array([l for l, _ in lines], int), map_scores=np.ones(len(lines)),
            map_points=np.array([p for _, p in lines]).reshape(len(lines), -1, 2)))
    return preds


def test_saved_gt_predictions_rescore_perfectly_in_every_task(tmp_path, handmade_dataroot, hand_val):
    pred_dir = write_predictions(tmp_path / "predictions", gt_sample_predictions(hand_val), hand_val)
    m = score_predictions(pred_dir, hand_val, handmade_dataroot, HANDMADE_VERSION, "hand_val")
    present = present_classes(hand_val)
    assert all(m["detection"]["per_class_AP"][c] == pytest.approx(1.0) for c in present)
    assert m["tracking"]["AMOTA"] >= 0.99
    assert m["planning"]["L2"]["avg"] == pytest.approx(0.0, abs=1e-3) and m["planning"]["collision"]["avg"] == 0
    assert m["planning"]["uniad"]["L2"]["3s"] == pytest.approx(0.0, abs=1e-3) and m["planning"]["num_samples"] > 0
    for group in ("car", "pedestrian"):
        assert m["motion"][group]["EPA"] == 1.0 and m["motion"][group]["minADE"] == pytest.approx(0, abs=1e-3)
    assert m["segmentation"]["mIoU"] == 1.0
    assert m["mapping"]["mAP"] == pytest.approx(1.0)
    # a second scoring of the same files gives the same numbers (nothing depends on the model)
    shutil.copytree(pred_dir, tmp_path / "copy")
    assert score_predictions(tmp_path / "copy", hand_val, handmade_dataroot, HANDMADE_VERSION, "hand_val") == m


def test_synthetic_val_split_gt_reaches_map_nds_amota_one(small_dataroot):
    version = "v1.0-mini"
    split = next((s for s in json.loads((small_dataroot / version / "splits.json").read_text()) if "val" in s), None)
    assert split is not None, "the synthetic set has no val split"
    records = load_records(small_dataroot, version, split, DATA)
    det, trk = gt_submissions(records)
    res = detection.evaluate_detection(det, str(small_dataroot), version, split)
    assert res.mAP >= 0.99 and res.NDS >= 0.99
    assert tracking.evaluate_tracking(trk, str(small_dataroot), version, split).AMOTA >= 0.99


def test_a_malformed_submission_is_a_user_error(handmade_dataroot, hand_val):
    from rctad.errors import UserError
    det, _ = gt_submissions(hand_val)
    det["results"][hand_val[0].token] = det["results"][hand_val[0].token][:1] * 501  # over the devkit's 500
    with pytest.raises(UserError, match="devkit rejected"):
        detection.evaluate_detection(det, str(handmade_dataroot), HANDMADE_VERSION, "hand_val")


def test_score_predictions_rejects_a_folder_without_prediction_files(tmp_path, handmade_dataroot, hand_val):
    from rctad.errors import UserError
    with pytest.raises(UserError, match="does not exist"):
        score_predictions(tmp_path / "nope", hand_val, handmade_dataroot, HANDMADE_VERSION, "hand_val")
    (tmp_path / "empty").mkdir()
    with pytest.raises(UserError, match="holds none of"):
        score_predictions(tmp_path / "empty", hand_val, handmade_dataroot, HANDMADE_VERSION, "hand_val")
    (tmp_path / "empty" / "planning.jsonl").write_text('{"sample_token": "x", "plan": null}\n')
    with pytest.raises(UserError, match="field plan: Input should be a valid list"):      # the schema first
        score_predictions(tmp_path / "empty", hand_val, handmade_dataroot, HANDMADE_VERSION, "hand_val")
    (tmp_path / "empty" / "planning.jsonl").write_text('{"sample_token": "x", "plan": %s}\n' % ([[0.0, 0.0]] * 6))
    with pytest.raises(UserError, match="sample x is not in the split being scored"):
        score_predictions(tmp_path / "empty", hand_val, handmade_dataroot, HANDMADE_VERSION, "hand_val")


def test_tracking_visits_scenes_in_token_order_whatever_the_hash_seed(monkeypatch, small_dataroot):
    """The devkit collects scenes in a set (hash order, PYTHONHASHSEED): our wrapper hands
    TrackingEvaluation the scenes sorted by token, so AMOTP's float sums do not depend on the process."""
    from collections import defaultdict

    from nuscenes.eval.tracking import algo, evaluate as trk_eval
    real_create, real_init, seen = trk_eval.create_tracks, algo.TrackingEvaluation.__init__, []

    def reversed_tracks(*args, **kwargs):   # the order another hash seed could give
        tracks = real_create(*args, **kwargs)
        out = defaultdict(tracks.default_factory)
        out.update(sorted(tracks.items(), reverse=True))
        return out

    def spy(self, tracks_gt, tracks_pred, *args, **kwargs):
        seen.append((list(tracks_gt), list(tracks_pred)))
        real_init(self, tracks_gt, tracks_pred, *args, **kwargs)

    monkeypatch.setattr(trk_eval, "create_tracks", reversed_tracks)
    monkeypatch.setattr(algo.TrackingEvaluation, "__init__", spy)
    records = load_records(small_dataroot, "v1.0-mini", "synth_train", DATA)   # 2 scenes
    _, trk = gt_submissions(records)
    result = tracking.evaluate_tracking(trk, str(small_dataroot), "v1.0-mini", "synth_train")
    scenes = {rec.scene_token for rec in records}
    assert len(scenes) > 1 and seen
    for gt_order, pred_order in seen:
        assert gt_order == sorted(scenes) and pred_order == sorted(pred_order)
    assert result.AMOTA >= 0.99
