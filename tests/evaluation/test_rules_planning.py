"""The planning rules pinned by hand-computed cases (issue 21): the static-trajectory threshold on both
sides, the yaw differences of a path that turns mid-way, the ego box's size and offset to 1 cm, the
counted-box rule, the GT-collision exclusion, the sample-skipping rules and both horizon reductions.
Needs no conftest (benchmarks/mutation.py runs it with --noconftest)."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rctad.data.records import Boxes
from rctad.errors import UserError
from rctad.evaluation import planning as P

FRONT = P.EGO_CENTER_OFFSET + P.EGO_LENGTH / 2  # 3.485 m ahead of the waypoint
REAR = P.EGO_CENTER_OFFSET - P.EGO_LENGTH / 2  # -0.599: the rear edge lies 0.599 m behind the waypoint
SIDE = P.EGO_WIDTH / 2


def test_documented_constants():
    assert (P.EGO_LENGTH, P.EGO_WIDTH, P.LIDAR_FORWARD_OFFSET) == (4.084, 1.85, 0.943)
    assert P.EGO_CENTER_OFFSET == pytest.approx(1.443)
    assert P.STATIC_MOVE_THRESHOLD == 0.5 and P.HORIZONS == {"1s": 2, "2s": 4, "3s": 6}


def boxes(*items) -> Boxes:
    """items: (x, y, w, l, yaw, num_pts)."""
    a = np.array(items, dtype=np.float64).reshape(-1, 6)
    n = len(a)
    return Boxes(np.c_[a[:, :2], np.zeros(n)], np.c_[a[:, 2:4], np.ones(n)], a[:, 4], np.zeros((n, 2)),
                 np.zeros(n, dtype=np.int64), [f"i{k}" for k in range(n)], a[:, 5].astype(np.int64), [""] * n)


def dot(x, y, num_pts=5):
    return (x, y, 0.02, 0.02, 0.0, num_pts)


def test_l2_per_step_is_euclidean():
    assert P.l2_per_step([[3.0, 4.0], [1.0, 1.0]], [[0.0, 0.0], [1.0, 2.0]]).tolist() == [5.0, 1.0]


def test_static_threshold_both_sides():
    below = np.array([[0.0, 0.25], [0.0, 0.7499]])  # 0.4999 m from first to last: static
    at = np.array([[0.0, 0.25], [0.0, 0.75]])  # exactly 0.5 m: moving
    assert P.trajectory_yaw(below).tolist() == [0.0, 0.0]
    assert P.trajectory_yaw(at) == pytest.approx([np.pi / 2, np.pi / 2])


def test_yaw_central_then_backward_differences():
    # origin prepended: path (0,0) (1,0) (2,1) (2,2) (1,2)
    traj = np.array([[1.0, 0.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0]])
    want = [np.arctan2(1, 2), np.arctan2(2, 1), np.arctan2(1, -1), np.arctan2(0, -1)]
    assert P.trajectory_yaw(traj) == pytest.approx(want)


def test_ego_box_extent_and_offset():
    (poly,) = P.ego_footprints(np.array([[10.0, 0.0]]))  # static: yaw 0
    assert poly.bounds == pytest.approx((10 - 0.599, -0.925, 10 + 3.485, 0.925))
    _, poly = P.ego_footprints(np.array([[0.0, 4.0], [0.0, 5.0]]))  # moving +y: yaw pi/2
    assert poly.bounds == pytest.approx((-0.925, 5 - 0.599, 0.925, 5 + 3.485), abs=1e-9)


@pytest.mark.parametrize("dx, dy, hit", [(FRONT - 0.02, 0, True), (FRONT + 0.02, 0, False),
                                         (REAR + 0.02, 0, True), (REAR - 0.02, 0, False),
                                         (1.0, SIDE - 0.02, True), (1.0, SIDE + 0.02, False),
                                         (1.0, -SIDE + 0.02, True), (1.0, -SIDE - 0.02, False)])
def test_collision_one_centimetre_each_side(dx, dy, hit):
    traj = np.array([[1.0, 0.0], [1.2, 0.0]])  # static: both boxes face +x
    got = P.collisions_per_step(traj, [boxes(dot(1.0 + dx, dy)), boxes(dot(1.2 + dx, dy))])
    assert got.tolist() == [hit, hit]


def test_only_boxes_with_points_count_and_missing_steps_are_free():
    traj = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    future = [boxes(dot(1.0, 0.0, num_pts=0)), boxes(dot(1.0, 0.0, num_pts=1), dot(50.0, 0.0, num_pts=0))]
    assert P.collisions_per_step(traj, future).tolist() == [False, True, False]


def test_constant_velocity_plan():
    hist = np.array([[-3.0, -1.0], [-1.0, -0.5], [0.0, 0.0]])
    assert P.constant_velocity_plan(hist[:2], [True, True], 3).tolist() == [[1, 0.5], [2, 1.0], [3, 1.5]]
    assert P.constant_velocity_plan(hist[:2], [True, False], 2).tolist() == [[0, 0], [0, 0]]
    three = np.array([[-3.0, -1.0], [-2.0, -0.5], [-1.0, 0.25]])  # the last row, not the second
    assert P.constant_velocity_plan(three, [True, True, True], 2).tolist() == [[1, -0.25], [2, -0.5]]
    assert P.constant_velocity_plan(np.zeros((0, 2)), [], 2).tolist() == [[0, 0], [0, 0]]
    assert P.constant_velocity_plan(hist[:2], [False, True]).shape == (6, 2)


def test_horizon_reductions():
    per_step = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    assert P.at_horizons(per_step, "vad") == {"1s": 1.5, "2s": 2.5, "3s": 3.5, "avg": 2.5}
    assert P.at_horizons(per_step, "uniad") == {"1s": 2.0, "2s": 4.0, "3s": 6.0, "avg": 4.0}


def test_protocol_names():
    for name in ("vad", " VAD ", "averaged", "st-p3", P.PROTOCOL_AVERAGED):
        assert P.resolve_protocol(name) == P.PROTOCOL_AVERAGED
    for name in ("uniad", "at_t", "at-t", P.PROTOCOL_AT_T.upper()):
        assert P.resolve_protocol(name) == P.PROTOCOL_AT_T
    with pytest.raises(UserError, match="unknown planning protocol 'x'"):
        P.resolve_protocol("x")
    with pytest.raises(UserError):
        P.at_horizons(np.ones(6), "nope")


def record(token, plan_steps=6, mask=None, future=None, history_last=(-1.0, 0.0), hist_ok=True):
    gt = np.c_[np.arange(1, plan_steps + 1, dtype=float), np.zeros(plan_steps)]  # 1 m per step along +x
    return SimpleNamespace(token=token, ego_future=gt,
                           ego_future_mask=np.ones(plan_steps, bool) if mask is None else np.asarray(mask),
                           future_boxes=[boxes() for _ in range(plan_steps)] if future is None else future,
                           ego_history=np.array([[-2.0, 0.0], history_last]), ego_history_mask=np.array([True, hist_ok]))


def test_accumulator_skips_and_missing():
    acc = P.PlanningAccumulator()
    assert not acc.add(np.zeros((6, 2)), record("short", plan_steps=5))
    assert not acc.add(np.zeros((6, 2)), record("gap", mask=[1, 1, 1, 0, 1, 1]))
    assert not acc.add(np.zeros((6, 2)), record("nobox", future=[boxes()] * 5))
    assert not acc.add(None, record("none"))
    assert acc.add(np.zeros((6, 2)), record("ok"))
    res = acc.result()
    assert (res.num_samples, res.num_skipped, res.num_missing) == (1, 3, 1)
    assert res.l2.tolist() == [1, 2, 3, 4, 5, 6]
    with pytest.raises(ValueError, match="shape"):
        acc.add(np.zeros((5, 2)), record("bad"))


def test_collision_where_gt_collides_is_not_counted_and_rates_are_percent():
    # obstacles on the GT path at step 3 (x = 3) and beside it at step 5 (y = 3): the plan strays to
    # y = 3 at step 5 only, and at step 3 shares the GT's collision (not counted)
    future = [boxes() for _ in range(6)]
    future[2] = boxes(dot(3.5, 0.0))
    future[4] = boxes(dot(5.5, 3.0))
    gt_path = np.c_[np.arange(1, 7, dtype=float), np.zeros(6)]
    plan = gt_path.copy()
    plan[4] = [5.0, 3.0]
    acc = P.PlanningAccumulator()
    acc.add(plan, record("a", future=future))
    acc.add(gt_path, record("b", future=future))
    res = acc.result()
    assert res.collision.tolist() == [0, 0, 0, 0, 50.0, 0]
    assert res.l2.tolist() == [0, 0, 0, 0, 1.5, 0]
    # the constant-velocity baseline: history (-1, 0) -> 1 m per step, the GT itself
    assert res.cv_l2.tolist() == [0] * 6 and res.cv_collision.tolist() == [0] * 6


def test_result_dict_blocks():
    acc = P.PlanningAccumulator()
    acc.add(np.zeros((6, 2)), record("ok", history_last=(0.0, 0.0)))
    d = acc.result("vad").to_dict()
    assert d["protocol"] == P.PROTOCOL_AVERAGED and d["uniad"]["protocol"] == P.PROTOCOL_AT_T
    assert d["L2"]["1s"] == 1.5 and d["uniad"]["L2"]["1s"] == 2.0 and d["baseline_cv"]["L2"]["3s"] == 3.5
    assert d["per_step"]["L2"] == [1, 2, 3, 4, 5, 6] and d["collision_variant"] == P.COLLISION_VARIANT
    assert (d["num_samples"], d["num_skipped"], d["num_missing"], d["ego_status_input"]) == (1, 0, 0, False)
    u = acc.result("uniad", ego_status_input=True).to_dict()
    assert u["vad"]["protocol"] == P.PROTOCOL_AVERAGED and u["L2"]["1s"] == 2.0 and u["ego_status_input"]
    assert u["baseline_cv"]["protocol"] == P.PROTOCOL_AT_T and u["baseline_cv"]["L2"]["1s"] == 2.0
    empty = P.PlanningAccumulator().result().to_dict()
    assert empty["L2"] == {"1s": None, "2s": None, "3s": None, "avg": None}
    assert empty["per_step"]["L2"] == [None] * 6 and empty["num_samples"] == 0


def test_evaluate_planning_matches_tokens():
    recs = [record("a"), record("b")]
    res = P.evaluate_planning(recs, {"a": np.zeros((6, 2))}, protocol="uniad", ego_status_input=True)
    assert (res.num_samples, res.num_missing, res.protocol, res.ego_status_input) == (1, 1, P.PROTOCOL_AT_T, True)


@settings(max_examples=25, deadline=None, derandomize=True)
@given(st.lists(st.floats(-3, 3), min_size=12, max_size=12), st.permutations(range(4)))
def test_metrics_invariant_to_sample_order_and_averaged_is_mean_of_steps(offsets, order):
    recs = [record(str(k)) for k in range(4)]
    plans = {str(k): recs[k].ego_future + np.array(offsets[3 * k: 3 * k + 2]) * (k + 1) for k in range(4)}
    base = P.evaluate_planning(recs, plans)
    shuffled = P.evaluate_planning([recs[k] for k in order], plans)
    assert shuffled.l2 == pytest.approx(base.l2) and shuffled.collision == pytest.approx(base.collision)
    at_t = P.at_horizons(base.l2, "uniad")
    averaged = P.at_horizons(base.l2, "vad")
    for name, n in P.HORIZONS.items():  # averaged L2 at t = the mean of the per-step (at-step) values 1..2t
        assert averaged[name] == pytest.approx(np.mean(base.l2[:n]))
        assert at_t[name] == pytest.approx(base.l2[n - 1])
    assert averaged["avg"] == pytest.approx(np.mean([averaged[k] for k in P.HORIZONS]))
