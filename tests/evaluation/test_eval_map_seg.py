"""Vector-map Chamfer AP and BEV segmentation IoU against hand-computed cases."""
import numpy as np
import pytest

from rctad.config import SEG_CLASSES
from rctad.data.records import Boxes, SampleRecord
from rctad.evaluation import mapping as M
from rctad.evaluation.segmentation import SegmentationAccumulator, evaluate_segmentation, range_bands
from rctad.geometry import BevGrid


def line(y, x0=0.0, x1=10.0, n=20):
    return np.stack([np.linspace(x0, x1, n), np.full(n, float(y))], axis=1)


def make_record(token, polylines):
    return SampleRecord(
        token=token, scene_token="s", scene_name="scene-0001", index_in_scene=0, timestamp=0,
        location="boston-seaport", cam_paths=[""] * 6, intrinsics=np.zeros((6, 3, 3)),
        cam_to_ego=np.tile(np.eye(4), (6, 1, 1)), image_hw=(8, 8), ego_to_global=np.eye(4), boxes=Boxes.empty(),
        agent_future=np.zeros((0, 12, 2)), agent_future_mask=np.zeros((0, 12), bool), ego_future=np.zeros((6, 2)),
        ego_future_mask=np.ones(6, bool), ego_history=np.zeros((3, 2)), ego_history_mask=np.zeros(3, bool),
        command=2, polylines=polylines)


def test_chamfer_of_parallel_lines_and_resampling():
    a = M.resample_polyline(line(0.0))
    b = M.resample_polyline(line(0.7, n=3))  # a 3-point GT and a 20-point prediction compare alike
    assert M.chamfer_matrix(a[None], b[None])[0, 0] == pytest.approx(0.7)
    half = M.resample_polyline(line(0.0, 0.0, 5.0))
    # A (0..10) to B (0..5): half of A is 0 away, the rest 0..5 m beyond B's end (mean 2.5 m) -> 1.25; B to A: 0
    assert M.chamfer_matrix(a[None], half[None])[0, 0] == pytest.approx(1.25 / 2, abs=0.02)


def test_voc_matching_does_not_fall_back_to_the_second_nearest_gt():
    gts = np.stack([M.resample_polyline(line(0.0)), M.resample_polyline(line(1.2))])
    preds = np.stack([M.resample_polyline(line(0.0)), M.resample_polyline(line(0.5))])
    dist = M.chamfer_matrix(preds, gts)
    assert M.match_sample(np.array([0.9, 0.8]), dist, 1.0).tolist() == [True, False]


def test_hand_computed_ap_and_thresholds():
    rec = make_record("a", {"divider": [line(0.0), line(20.0)]})
    preds = [M.MapPrediction("divider", 0.9, line(0.0)), M.MapPrediction("divider", 0.8, line(-40.0)),
             M.MapPrediction("divider", 0.7, line(20.7))]  # 0.7 m off: a TP at 1.0 and 1.5 m only
    res = M.evaluate_mapping([rec], {"a": preds}).to_dict()
    ap = res["AP"]["divider"]
    # 1.0 m: TP, FP, TP -> recall .5 .5 1, precision 1 .5 .667 -> AP = .5 * 1 + .5 * 2/3
    assert ap["1.0"] == pytest.approx(0.5 + 0.5 * 2 / 3) and ap["1.5"] == pytest.approx(0.5 + 0.5 * 2 / 3)
    assert ap["0.5"] == pytest.approx(0.5)  # TP, FP, FP: recall reaches .5 at precision 1
    assert res["AP"]["boundary"] == {"0.5": None, "1.0": None, "1.5": None}  # no GT: left out of mAP
    assert res["mAP"] == pytest.approx(np.mean([0.5, 0.5 + 1 / 3, 0.5 + 1 / 3]))


def test_gt_as_predictions_gives_map_one_and_no_predictions_zero():
    recs = [make_record("a", {"divider": [line(0.0)], "ped_crossing": [line(3.0, 0, 2)], "boundary": [line(-5.0)]}),
            make_record("b", {"divider": [line(1.0), line(8.0)], "boundary": []})]
    preds = {r.token: [M.MapPrediction(c, 1.0, p) for c, ps in r.polylines.items() for p in ps] for r in recs}
    assert M.evaluate_mapping(recs, preds).to_dict()["mAP"] == pytest.approx(1.0)
    empty = M.evaluate_mapping(recs, {}).to_dict()
    assert empty["mAP"] == 0.0 and empty["AP"]["divider"]["1.5"] == 0.0


def test_polylines_from_json():
    p = M.polylines_from_json([{"label": 1, "score": 0.3, "points": line(0).tolist()}])
    assert p[0].label == "divider" and p[0].points.shape == (20, 2)


def test_iou_is_accumulated_over_the_split_not_averaged_per_sample():
    c, h, w = len(SEG_CLASSES), 1, 4
    pred, gt = np.zeros((2, c, h, w), bool), np.zeros((2, c, h, w), bool)
    pred[0, 0, 0, :2], gt[0, 0, 0, :1] = True, True   # I = 1, U = 2
    gt[1, 0] = True                                   # I = 0, U = 4
    pred[0, 4], gt[0, 4] = True, True                 # vehicle: perfect
    res = evaluate_segmentation(pred, gt, BevGrid(51.2, (h, w))).to_dict()
    assert res["IoU"]["drivable_area"] == pytest.approx(1 / 6)  # a per-sample mean would give 0.25
    assert res["IoU"]["vehicle"] == 1.0 and res["IoU"]["walkway"] is None
    assert res["mIoU"] == pytest.approx((1 / 6 + 1) / 2) and res["grid"]["hw"] == [1, 4]


def test_segmentation_accumulator_adds_samples_and_gt_is_perfect():
    rng = np.random.default_rng(0)
    gt = rng.random((3, len(SEG_CLASSES), 5, 5)) > 0.5
    acc = SegmentationAccumulator()
    for g in gt:
        acc.add(g, g)
    res = acc.result()
    assert res.miou == 1.0 and res.num_samples == 3
    with pytest.raises(ValueError):
        acc.add(gt[0][:2], gt[0][:2])


def test_iou_by_range_splits_the_grid_into_square_rings():
    grid = BevGrid(40.0, (8, 8))                        # 10 m cells; centres at +-5, 15, 25, 35 m
    names, band = range_bands(grid)
    assert names == ["0-15 m", "15-30 m", "30-40 m"]
    assert band[3, 3] == 0 and band[2, 4] == 1 and band[0, 7] == 2 and band[7, 4] == 2
    pred, gt = np.zeros((1, len(SEG_CLASSES), 8, 8), bool), np.zeros((1, len(SEG_CLASSES), 8, 8), bool)
    gt[0, 0] = True                                     # drivable everywhere
    pred[0, 0, 2:6, 2:6] = True                         # found within 20 m only
    res = evaluate_segmentation(pred, gt, grid).to_dict()
    bands = res["by_range"]["bands"]
    assert bands["0-15 m"]["IoU"]["drivable_area"] == 1.0
    assert bands["15-30 m"]["IoU"]["drivable_area"] == pytest.approx(12 / 32)
    assert bands["30-40 m"]["IoU"]["drivable_area"] == 0.0
    assert bands["30-40 m"]["IoU"]["vehicle"] is None and bands["0-15 m"]["mIoU"] == 1.0
    assert res["IoU"]["drivable_area"] == pytest.approx(16 / 64)   # the bands partition the whole grid


def test_range_bands_drop_edges_the_grid_does_not_reach():
    assert range_bands(BevGrid(30.0, (10, 10)))[0] == ["0-15 m", "15-30 m"]
    names, band = range_bands(BevGrid(16.0, (4, 4)))     # centres at 4 and 12 m: no cell at 15-16 m
    assert names == ["0-16 m"] and (band == 0).all()


def test_console_line_shows_mIoU_by_range():
    from rctad.evaluation.summary import format_metrics
    grid = BevGrid(40.0, (8, 8))
    pred = np.zeros((1, len(SEG_CLASSES), 8, 8), bool)
    pred[0, 0] = True
    seg = evaluate_segmentation(pred, pred.copy(), grid).to_dict()
    line = next(x for x in format_metrics({"segmentation": seg}).splitlines() if x.startswith("segment."))
    assert "by range: 0-15 m 1.000, 15-30 m 1.000, 30-40 m 1.000" in line
    assert "by range" not in format_metrics({"segmentation": {"mIoU": 0.5}})
