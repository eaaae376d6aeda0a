"""Planning metrics (Table I) against hand-computed cases: L2 under both protocols, SparseDrive yaw and
collision rule, GT-collision exclusion, skipping, the constant-velocity baseline."""
import numpy as np
import pytest

from rctad.data.records import Boxes, SampleRecord
from rctad.evaluation import planning as P


def make_boxes(centers, wl=(1.0, 4.0), num_pts=10, yaw=0.0):
    n = len(centers)
    c = np.zeros((n, 3))
    c[:, :2] = np.asarray(centers, float).reshape(n, 2)
    wlh = np.tile([wl[0], wl[1], 1.5], (n, 1))
    return Boxes(c, wlh, np.full(n, yaw), np.zeros((n, 2)), np.zeros(n, dtype=np.int64), [f"i{k}" for k in range(n)],
                 np.full(n, num_pts, dtype=np.int64), [""] * n)


def make_record(token, future, mask=None, future_boxes=None, history=None, history_mask=None):
    future = np.asarray(future, float)
    return SampleRecord(
        token=token, scene_token="s", scene_name="scene-0001", index_in_scene=0, timestamp=0,
        location="boston-seaport", cam_paths=[""] * 6, intrinsics=np.zeros((6, 3, 3)),
        cam_to_ego=np.tile(np.eye(4), (6, 1, 1)), image_hw=(8, 8), ego_to_global=np.eye(4),
        boxes=Boxes.empty(), agent_future=np.zeros((0, 12, 2)), agent_future_mask=np.zeros((0, 12), bool),
        ego_future=future, ego_future_mask=np.ones(len(future), bool) if mask is None else np.asarray(mask),
        ego_history=np.zeros((3, 2)) if history is None else np.asarray(history, float),
        ego_history_mask=np.zeros(3, bool) if history_mask is None else np.asarray(history_mask),
        command=2, future_boxes=future_boxes if future_boxes is not None else [Boxes.empty() for _ in future])


STRAIGHT = np.stack([np.arange(1, 7) * 2.0, np.zeros(6)], axis=1)  # 2 m per step along +x


def test_averaged_and_at_t_l2_differ():
    plan = STRAIGHT + np.stack([np.zeros(6), np.arange(6.0)], axis=1)  # errors 0, 1, ..., 5 m
    res = P.evaluate_planning([make_record("a", STRAIGHT)], {"a": plan})
    d = res.to_dict()
    assert d["protocol"] == P.PROTOCOL_AVERAGED
    assert d["L2"] == pytest.approx({"1s": 0.5, "2s": 1.5, "3s": 2.5, "avg": 1.5})
    assert d["uniad"]["L2"] == pytest.approx({"1s": 1.0, "2s": 3.0, "3s": 5.0, "avg": 3.0})
    assert d["per_step"]["L2"] == pytest.approx([0, 1, 2, 3, 4, 5])
    at_t = P.evaluate_planning([make_record("a", STRAIGHT)], {"a": plan}, protocol=P.PROTOCOL_AT_T).to_dict()
    assert at_t["L2"]["3s"] == pytest.approx(5.0) and at_t["vad"]["L2"]["3s"] == pytest.approx(2.5)


def test_l2_is_averaged_over_samples_per_step():
    recs = [make_record("a", STRAIGHT), make_record("b", STRAIGHT)]
    res = P.evaluate_planning(recs, {"a": STRAIGHT + [0, 1.0], "b": STRAIGHT + [0, 3.0]})
    assert res.to_dict()["L2"] == pytest.approx({"1s": 2.0, "2s": 2.0, "3s": 2.0, "avg": 2.0})
    assert res.num_samples == 2


def test_yaw_central_differences_and_static_rule():
    traj = np.array([[1.0, 0.0], [2.0, 1.0], [3.0, 3.0]])
    expected = [np.arctan2(1, 2), np.arctan2(3, 2), np.arctan2(2, 1)]  # origin prepended; last backward
    assert P.trajectory_yaw(traj) == pytest.approx(expected)
    left = np.stack([np.zeros(6), np.arange(1, 7.0)], axis=1)
    assert P.trajectory_yaw(left) == pytest.approx(np.full(6, np.pi / 2))
    creeping_left = np.stack([np.zeros(6), np.linspace(0.1, 0.55, 6)], axis=1)  # first-to-last move 0.45 m
    assert P.trajectory_yaw(creeping_left) == pytest.approx(np.zeros(6))  # static rule: straight ahead, not pi/2


def test_ego_box_is_shifted_forward_along_yaw():
    poly = P.ego_footprints(np.stack([np.arange(1, 7) * 2.0, np.zeros(6)], axis=1))[0]
    minx, miny, maxx, maxy = poly.bounds
    # waypoint x = 2 m; SparseDrive: 0.5 m ahead of the lidar, which sits 0.943 m ahead of the rear axle
    assert (minx + maxx) / 2 == pytest.approx(2.0 + 0.5 + 0.943) and maxx - minx == pytest.approx(P.EGO_LENGTH)
    assert maxy - miny == pytest.approx(P.EGO_WIDTH)


def obstacle_scene():
    """An obstacle left of the GT path at step 3, a point-less box on the path at step 1."""
    steps = [Boxes.empty() for _ in range(6)]
    steps[0] = make_boxes([[2.0, 0.0]], num_pts=0)  # no lidar points: never counts
    steps[2] = make_boxes([[6.0, 3.0]])              # y in [2.5, 3.5]
    return steps


def test_collision_only_at_the_swerve_step_and_protocols_differ():
    plan = STRAIGHT.copy()
    plan[2, 1] = 2.0  # swerve left into the obstacle at step 3 only
    rec = make_record("a", STRAIGHT, future_boxes=obstacle_scene())
    col = P.collisions_per_step(plan, rec.future_boxes)
    assert col.tolist() == [False, False, True, False, False, False]
    d = P.evaluate_planning([rec], {"a": plan}).to_dict()
    assert d["per_step"]["collision"] == pytest.approx([0, 0, 100, 0, 0, 0])
    assert d["collision"] == pytest.approx({"1s": 0.0, "2s": 25.0, "3s": 100 / 6, "avg": (25 + 100 / 6) / 3})
    assert d["uniad"]["collision"] == pytest.approx({"1s": 0.0, "2s": 0.0, "3s": 0.0, "avg": 0.0})


def test_step_where_gt_collides_is_not_counted():
    steps = [Boxes.empty() for _ in range(6)]
    steps[5] = make_boxes([[12.0, 0.0]])  # sits on the GT path at step 6
    rec = make_record("a", STRAIGHT, future_boxes=steps)
    assert P.collisions_per_step(STRAIGHT, steps)[5]
    res = P.evaluate_planning([rec], {"a": STRAIGHT + [0.0, 0.5]})
    assert res.to_dict()["per_step"]["collision"] == pytest.approx([0] * 6)


def test_gt_as_prediction_is_perfect_and_incomplete_futures_are_skipped():
    recs = [make_record("a", STRAIGHT, future_boxes=obstacle_scene()),
            make_record("b", STRAIGHT, mask=[True] * 5 + [False]), make_record("c", STRAIGHT)]
    res = P.evaluate_planning(recs, {r.token: r.ego_future for r in recs[:2]})
    d = res.to_dict()
    assert d["L2"] == pytest.approx({"1s": 0, "2s": 0, "3s": 0, "avg": 0})
    assert d["collision"]["avg"] == 0.0 and d["uniad"]["L2"]["3s"] == 0.0
    assert (res.num_samples, res.num_skipped, res.num_missing) == (1, 1, 1)


def test_constant_velocity_baseline_uses_the_past_only():
    hist = [[-3.0, 0.0], [-2.0, 0.0], [-1.0, 0.0]]
    cv = P.constant_velocity_plan(np.array(hist), np.ones(3, bool))
    assert cv == pytest.approx(np.stack([np.arange(1, 7.0), np.zeros(6)], axis=1))
    assert P.constant_velocity_plan(np.array(hist), np.array([True, True, False])) == pytest.approx(np.zeros((6, 2)))
    gt = np.stack([np.arange(1, 7.0), np.zeros(6)], axis=1)
    rec = make_record("a", gt, history=hist, history_mask=np.ones(3, bool))
    d = P.evaluate_planning([rec], {"a": gt + [0, 1.0]}).to_dict()
    assert d["baseline_cv"]["L2"]["3s"] == pytest.approx(0.0) and d["L2"]["3s"] == pytest.approx(1.0)


def test_no_countable_sample_gives_none_not_a_crash():
    d = P.evaluate_planning([make_record("b", STRAIGHT, mask=[False] * 6)], {}).to_dict()
    assert d["L2"]["1s"] is None and d["num_samples"] == 0


def test_protocol_names_resolve_and_bad_ones_are_user_errors():
    from rctad.errors import UserError
    plan = STRAIGHT + np.stack([np.zeros(6), np.arange(6.0)], axis=1)
    res = P.evaluate_planning([make_record("a", STRAIGHT)], {"a": plan}, protocol="uniad")
    assert res.protocol == P.PROTOCOL_AT_T and res.to_dict()["L2"]["1s"] == pytest.approx(1.0)
    with pytest.raises(UserError):
        P.evaluate_planning([make_record("a", STRAIGHT)], {"a": plan}, protocol="mean")
