"""The closed loop's kinematic bicycle and plan tracker against steps computed by hand."""
import numpy as np
import pytest

from rctad.closedloop.vehicle import CarState, PlanTracker, bicycle_step, execute


def test_straight_step_by_hand():
    s = bicycle_step(CarState(0.0, 0.0, 0.0, 10.0), accel=1.0, steer=0.0)
    assert (s.x, s.y, s.yaw, s.v) == pytest.approx((1.0, 0.0, 0.0, 10.1))


def test_steered_step_by_hand():
    # yaw += v tan(delta) / L dt = 5 * tan(0.1) / 2.588 * 0.1
    s = bicycle_step(CarState(0.0, 0.0, 0.0, 5.0), accel=0.0, steer=0.1)
    assert s.x == pytest.approx(0.5) and s.y == pytest.approx(0.0)
    assert s.yaw == pytest.approx(0.0193846, abs=1e-6)


def test_heading_moves_position():
    s = bicycle_step(CarState(1.0, 2.0, np.pi / 2, 4.0), accel=0.0, steer=0.0)
    assert (s.x, s.y) == pytest.approx((1.0, 2.4))


def test_clamps_brake_and_speed_never_negative():
    assert bicycle_step(CarState(0, 0, 0, 10.0), accel=-10.0, steer=0.0).v == pytest.approx(9.4)   # 6 m/s^2
    assert bicycle_step(CarState(0, 0, 0, 0.2), accel=-6.0, steer=0.0).v == 0.0
    a = bicycle_step(CarState(0, 0, 0, 5.0), accel=0.0, steer=2.0).yaw
    b = bicycle_step(CarState(0, 0, 0, 5.0), accel=0.0, steer=0.6).yaw
    assert a == pytest.approx(b)                                                                   # 0.6 rad


def test_pure_pursuit_by_hand():
    # plan along the x axis; car 0.5 m left of it at 5 m/s: look-ahead 3 + 0.6 * 5 = 6 m -> target (6, 0),
    # seen at (6, -0.5): delta = atan(2 * 2.588 * sin(atan2(-0.5, 6)) / hypot(6, 0.5))
    plan = np.stack([np.arange(1, 7) * 5.0, np.zeros(6)], 1)
    tr = PlanTracker(plan, np.zeros(3))
    assert tr.steer(CarState(0.0, 0.5, 0.0, 5.0)) == pytest.approx(-0.0712722, abs=1e-6)
    assert tr.target_speed(0.0) == pytest.approx(10.0)


def test_tracking_a_straight_plan_keeps_speed():
    plan = np.stack([np.arange(1, 7) * 5.0, np.zeros(6)], 1)        # 10 m/s
    states = execute(CarState(0.0, 0.0, 0.0, 10.0), plan)
    assert len(states) == 5
    assert states[-1].x == pytest.approx(5.0) and states[-1].y == pytest.approx(0.0)
    assert states[-1].v == pytest.approx(10.0)


def test_a_plan_inside_one_metre_is_a_stop():
    tr = PlanTracker(np.zeros((6, 2)), np.zeros(3))
    s = CarState(0.0, 0.0, 0.0, 5.0)
    assert tr.steer(s) == 0.0 and tr.target_speed(0.0) == 0.0
    assert bicycle_step(s, tr.accel(s, 0.0), 0.0).v == pytest.approx(4.4)    # 3 * (0 - 5) clamped to -6


def test_plan_in_a_rotated_frame():
    # the same straight plan made at a pose facing +y: the car drives up the y axis
    plan = np.stack([np.arange(1, 7) * 5.0, np.zeros(6)], 1)
    states = execute(CarState(3.0, 0.0, np.pi / 2, 10.0), plan)
    assert (states[-1].x, states[-1].y) == pytest.approx((3.0, 5.0), abs=1e-9)
