"""The robustness rules pinned by hand-computed cases (issue 21): RR and CE in both metric directions,
pooling by mean over three severities (not the first, last, min or max), the zero / missing / non-finite
denominators, the AUROC's half credit for ties, and mRR / mCE over the corruptions that have a value.
Needs no conftest (benchmarks/mutation.py runs it with --noconftest)."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rctad.evaluation import robustness as R


def test_direction_table():
    assert R.HIGHER_IS_BETTER == {"NDS": True, "mAP": True, "AMOTA": True, "mIoU": True, "EPA": True,
                                  "L2": False, "collision": False, "minADE": False, "minFDE": False,
                                  "PDMS": True, "NC": True}


def test_resilience_rate_both_directions():
    assert R.resilience_rate(0.3, 0.6, True) == 0.5
    assert R.resilience_rate(2.0, 1.0, False) == 0.5  # L2 doubled: RR 1/2
    assert R.resilience_rate(1.0, 0.0, True) is None and R.resilience_rate(0.0, 1.0, False) is None
    assert R.resilience_rate(None, 1.0, True) is None and R.resilience_rate(1.0, None, False) is None
    assert R.resilience_rate(math.nan, 1.0, True) is None and R.resilience_rate(1.0, math.inf, True) is None


def test_corruption_error_both_directions():
    assert R.corruption_error(0.6, 0.2, True) == pytest.approx(0.5)  # (1 - .6) / (1 - .2)
    assert R.corruption_error(3.0, 2.0, False) == 1.5
    assert R.corruption_error(None, 0.2, True) is None and R.corruption_error(0.6, None, True) is None
    assert R.corruption_error(0.5, 1.0, True) is None  # baseline perfect: 1 - b = 0
    assert R.corruption_error(1.0, 0.0, False) is None


def test_pool_by_mean_of_three_severities():
    assert R.pool_severities({1: 0.1, 3: 0.2, 5: 0.6}) == pytest.approx(0.3)  # not first / last / median
    assert R.pool_severities({1: 0.1, 3: None, 5: math.nan, 4: 0.3}) == pytest.approx(0.2)
    assert R.pool_severities({1: None}) is None and R.pool_severities({}) is None


def test_auroc_ties_and_classes():
    assert R.auroc([0.9, 0.8, 0.1, 0.2], [True, True, False, False]) == 1.0
    assert R.auroc([0.1, 0.2, 0.9], [True, False, False]) == 0.0
    assert R.auroc([0.5, 0.5, 0.5, 0.5], [True, False, True, False]) == 0.5  # ties: half credit
    # pos {0.7, 0.3}, neg {0.3, 0.1}: pairs 1 + 1 + 0.5 + 1 = 3.5 of 4
    assert R.auroc([0.7, 0.3, 0.3, 0.1], [True, True, False, False]) == 0.875
    assert R.auroc([0.1, 0.2], [True, True]) is None and R.auroc([0.1], [False]) is None
    assert R.reliability_auroc([0.1, 0.9, 0.8], [True, False, False]) == 1.0  # 1 - R_t


def test_metric_robustness_higher_is_better_with_baseline():
    grid = {"fog": {1: 0.5, 3: 0.4, 5: 0.3}, "snow": {1: 0.2, 3: None, 5: 0.2}, "rain": {1: None}}
    base = {"fog": {1: 0.2, 3: 0.2, 5: 0.2}, "snow": {1: 0.6, 5: 0.6}}
    out = R.metric_robustness("NDS", 0.5, grid, base, "bev")
    assert out.higher_is_better and out.baseline == "bev" and out.clean == 0.5
    assert out.per_corruption["fog"] == pytest.approx({"value": 0.4, "RR": 0.8, "CE": 0.75})
    assert out.per_corruption["snow"] == pytest.approx({"value": 0.2, "RR": 0.4, "CE": 2.0})
    assert out.per_corruption["rain"] == {"value": None, "RR": None, "CE": None}
    assert out.mRR == pytest.approx(0.6) and out.mCE == pytest.approx(1.375)


def test_metric_robustness_lower_is_better_and_missing_baseline():
    out = R.metric_robustness("L2", 1.0, {"fog": {1: 1.0, 3: 2.0, 5: 3.0}, "dark": {1: 4.0}},
                              {"fog": {1: 1.0, 3: 1.0, 5: 1.0}})
    assert not out.higher_is_better
    assert out.per_corruption["fog"] == pytest.approx({"value": 2.0, "RR": 0.5, "CE": 2.0})
    assert out.per_corruption["dark"] == pytest.approx({"value": 4.0, "RR": 0.25, "CE": None})
    assert out.mRR == pytest.approx(0.375) and out.mCE == pytest.approx(2.0)
    none = R.metric_robustness("NDS", 0.5, {"fog": {1: 0.2}})
    assert none.mCE is None and none.per_corruption["fog"]["CE"] is None and none.mRR == pytest.approx(0.4)
    assert R.metric_robustness("NDS", 0.5, {}).mRR is None
    assert R.metric_robustness("NDS", 2.0, {"fog": {1: 1.0}}, higher_is_better=False).mRR == 2.0


def test_summary_layout():
    s = R.robustness_summary({"NDS": (0.5, {"fog": {1: 0.25}}, None)}, "bev", {"fog": 0.75})
    assert s["protocol"] == R.PROTOCOL and s["baseline"] == "bev" and s["auroc"] == {"fog": 0.75}
    assert s["metrics"]["NDS"]["mRR"] == 0.5 and s["metrics"]["NDS"]["metric"] == "NDS"
    assert R.robustness_summary({}, None)["auroc"] == {}


@settings(max_examples=30, deadline=None, derandomize=True)
@given(st.floats(0.01, 10.0), st.booleans(), st.lists(st.floats(0.0, 1.0), min_size=2, max_size=12),
       st.randoms(use_true_random=False))
def test_rr_of_a_run_against_itself_is_one_and_auroc_ignores_order(clean, hib, scores, rnd):
    out = R.metric_robustness("x", clean, {"fog": {1: clean, 3: clean, 5: clean}}, higher_is_better=hib)
    assert out.mRR == pytest.approx(1.0) and out.per_corruption["fog"]["RR"] == pytest.approx(1.0)
    labels = [i % 2 == 0 for i in range(len(scores))]
    pairs = list(zip(scores, labels))
    rnd.shuffle(pairs)
    assert R.auroc(*zip(*pairs)) == pytest.approx(R.auroc(scores, labels))
    flipped = R.auroc([-s for s in scores], labels)
    assert flipped == pytest.approx(1.0 - R.auroc(scores, labels))
