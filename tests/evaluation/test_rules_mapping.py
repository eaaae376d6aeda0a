"""The vector-map rules pinned by hand-computed cases (issue 21): arc-length resampling, the symmetric
Chamfer distance (both directed means, halved), the inclusive threshold on both sides, the VOC-style
greedy match without fall-back, the precision envelope (an FP before two TPs), classes without GT left
out of the mAP, and the result's independence of sample order. Needs no conftest
(benchmarks/mutation.py runs it with --noconftest)."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from rctad.evaluation import mapping as M


def test_documented_constants():
    assert M.THRESHOLDS == (0.5, 1.0, 1.5) and M.RESAMPLE_POINTS == 100


def test_resample_by_arc_length():
    got = M.resample_polyline(np.array([[0, 0], [1, 0], [1, 3]]), 5)
    assert got.tolist() == [[0, 0], [1, 0], [1, 1], [1, 2], [1, 3]]
    assert M.resample_polyline(np.array([[2.0, 3.0]]), 3).tolist() == [[2, 3]] * 3
    assert M.resample_polyline(np.array([[2.0, 3.0], [2.0, 3.0]]), 2).tolist() == [[2, 3]] * 2
    assert M.resample_polyline(np.array([[0, 0], [1, 0]])).shape == (100, 2)


def line(x0, x1, y=0.0, n=101):
    return np.c_[np.linspace(x0, x1, n), np.full(n, y)]


def test_chamfer_is_the_mean_of_both_directed_means():
    d = M.chamfer_matrix(np.stack([line(0, 1)]), np.stack([line(0, 1, 1.0), line(0, 3)]))
    # parallel at 1 m: 1; [0, 1] inside [0, 3]: (0 + mean over [0, 3] of max(0, x - 1)) / 2 = (2/3) / 2
    assert d.shape == (1, 2) and d[0, 0] == pytest.approx(1.0) and d[0, 1] == pytest.approx(1 / 3, abs=1e-2)  # 100 resampled points


def test_threshold_is_inclusive_and_match_is_greedy_without_fallback():
    dist = np.array([[0.5], [0.5 + 1e-9]])
    assert M.match_sample(np.array([0.9]), dist[:1], 0.5).tolist() == [True]
    assert M.match_sample(np.array([0.8]), dist[1:], 0.5).tolist() == [False]
    # both predictions nearest to GT 0; the lower-scored one is an FP although GT 1 is within 1 m
    dist = np.array([[0.1, 0.9], [0.2, 0.8]])
    assert M.match_sample(np.array([0.3, 0.7]), dist, 1.0).tolist() == [False, True]
    assert M.match_sample(np.array([0.5, 0.5]), dist, 1.0).tolist() == [True, False]  # tie: first wins
    assert M.match_sample(np.array([0.5]), np.zeros((1, 0)), 1.0).tolist() == [False]
    # fewer predictions than GT: one prediction nearest to the third GT is a TP (one flag per GT)
    assert M.match_sample(np.array([0.5]), np.array([[3.0, 2.0, 0.1]]), 1.0).tolist() == [True]


def test_voc_ap_envelope_and_edges():
    assert M.voc_ap(np.array([False, True, True]), 2) == pytest.approx(2 / 3)  # envelope lifts the .5
    assert M.voc_ap(np.array([True, False, True]), 2) == pytest.approx(0.5 + 0.5 * 2 / 3)
    assert M.voc_ap(np.array([True]), 2) == 0.5 and M.voc_ap(np.array([False]), 1) == 0.0
    assert M.voc_ap(np.array([], dtype=bool), 3) == 0.0
    with pytest.raises(ValueError):
        M.voc_ap(np.array([True]), 0)


def rec(token, **polylines):
    return SimpleNamespace(token=token, polylines=polylines)


def pred(label, score, pts):
    return M.MapPrediction(label, score, np.asarray(pts, dtype=float))


def test_evaluate_mapping_thresholds_and_mean():
    records = [rec("a", divider=[line(0, 10)], boundary=[line(0, 10, 5.0)]), rec("b", divider=[np.zeros((0, 2))])]
    preds = {"a": [pred("divider", 0.9, line(0, 10, 0.7)), pred("boundary", 0.8, line(0, 10, 5.2)),
                   pred("boundary", 0.95, line(0, 10, 20.0))],
             "b": [pred("divider", 0.1, line(0, 1))]}
    res = M.evaluate_mapping(records, preds)
    assert res.num_gt == {"ped_crossing": 0, "divider": 1, "boundary": 1}
    assert res.num_pred == {"ped_crossing": 0, "divider": 2, "boundary": 2}
    assert res.ap["ped_crossing"] == {"0.5": None, "1.0": None, "1.5": None}
    assert res.ap["divider"] == {"0.5": 0.0, "1.0": 1.0, "1.5": 1.0}  # 0.7 m off
    assert res.ap["boundary"] == {"0.5": 0.5, "1.0": 0.5, "1.5": 0.5}  # an FP (score .95) before the TP
    assert res.map == pytest.approx(3.5 / 6)
    d = res.to_dict()
    assert d["protocol"] == M.PROTOCOL and d["mAP"] == res.map and d["AP"] == res.ap
    shuffled = M.evaluate_mapping(records[::-1], preds)
    assert shuffled.ap == res.ap
    assert M.evaluate_mapping([rec("a")], {}).map is None


def test_polylines_from_json():
    got = M.polylines_from_json([{"label": 1, "score": "0.5", "points": [[0, 0], [1, 1]]},
                                 {"label": "boundary", "score": 1, "points": [[0, 0]]}])
    assert [p.label for p in got] == ["divider", "boundary"] and got[0].score == 0.5
    assert got[0].points.dtype == np.float64 and got[0].points.shape == (2, 2)
