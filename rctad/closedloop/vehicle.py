"""How the car executes a plan in closed loop: a kinematic bicycle at 10 Hz, pure-pursuit steering and
a proportional speed controller.

State: the pose of the nuScenes ego frame (the rear axle) x, y, yaw and the speed v >= 0. One step of
DT = 0.1 s (explicit Euler, the rear axle as reference point):

    x += v cos(yaw) DT,   y += v sin(yaw) DT,   yaw += v tan(delta) / WHEELBASE DT,   v = max(0, v + a DT)

with the steering angle delta clamped to +-MAX_STEER and the acceleration a to [-MAX_BRAKE, MAX_ACCEL].

A plan is 6 waypoints (x, y) at 0.5 s steps in the ego frame of the key frame it was made at, as every
planner of the toolkit outputs. Until the next key frame (5 steps) the controller tracks it:

* steering, pure pursuit (Coulter 1992): the target is the point of the plan polyline (the key frame's
  origin prepended) at LOOKAHEAD_MIN + LOOKAHEAD_GAIN * v metres of arc length ahead of the point of
  the polyline nearest the rear axle; with alpha its bearing and l_d its distance from the rear axle,
  delta = atan(2 WHEELBASE sin(alpha) / l_d);
* speed: the plan's own speed at the next step (its arc length over time, piecewise linear between the
  waypoints) is the target v*, and a = SPEED_GAIN (v* - v);
* a plan whose last waypoint lies within STANDING_RADIUS of the origin is a stop (as NeuroNCAP's
  vehicle model reads it): v* = 0 and the wheel is held straight.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DT = 0.1                  # s, the simulation step (10 Hz)
STEPS_PER_KEYFRAME = 5    # key frames every 0.5 s
PLAN_DT = 0.5             # s between plan waypoints
WHEELBASE = 2.588         # m, the nuScenes car (Renault Zoe)
MAX_STEER = 0.6           # rad
MAX_ACCEL = 3.0           # m/s^2
MAX_BRAKE = 6.0           # m/s^2, NeuroNCAP's clamp on the tracker's acceleration
LOOKAHEAD_MIN = 3.0       # m
LOOKAHEAD_GAIN = 0.6      # s: the look-ahead grows with speed
SPEED_GAIN = 3.0          # 1/s
STANDING_RADIUS = 1.0     # m


@dataclass(frozen=True)
class CarState:
    x: float
    y: float
    yaw: float
    v: float

    @property
    def pose(self) -> np.ndarray:
        return np.array([self.x, self.y, self.yaw])


def bicycle_step(state: CarState, accel: float, steer: float, dt: float = DT) -> CarState:
    """One explicit-Euler step of the kinematic bicycle (module doc); inputs are clamped."""
    a = float(np.clip(accel, -MAX_BRAKE, MAX_ACCEL))
    delta = float(np.clip(steer, -MAX_STEER, MAX_STEER))
    v = state.v
    return CarState(state.x + v * np.cos(state.yaw) * dt, state.y + v * np.sin(state.yaw) * dt,
                    state.yaw + v * np.tan(delta) / WHEELBASE * dt, max(0.0, v + a * dt))


def to_frame(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Global (N, 2) points -> the frame of pose (x, y, yaw)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    d = np.asarray(points, float) - pose[:2]
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)


def to_global(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """(N, 2) points in the frame of pose (x, y, yaw) -> global."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    p = np.asarray(points, float)
    return np.stack([pose[0] + c * p[:, 0] - s * p[:, 1], pose[1] + s * p[:, 0] + c * p[:, 1]], axis=1)


class PlanTracker:
    """Tracks one plan (6, 2), given in the ego frame of `pose0`, over the steps to the next key frame."""

    def __init__(self, plan: np.ndarray, pose0: np.ndarray):
        plan = np.asarray(plan, float).reshape(-1, 2)
        self.stop = bool(np.linalg.norm(plan[-1]) < STANDING_RADIUS)
        self.path = to_global(np.concatenate([np.zeros((1, 2)), plan]), pose0)        # (7, 2) global
        seg = np.linalg.norm(np.diff(self.path, axis=0), axis=1)
        self.arc = np.concatenate([[0.0], np.cumsum(seg)])                             # (7,)
        self.times = np.arange(len(self.path)) * PLAN_DT

    def target_speed(self, t: float) -> float:
        """The plan's speed over the step starting at time t after its key frame (0 for a stop)."""
        if self.stop:
            return 0.0
        a, b = np.interp([t, t + DT], self.times, self.arc)
        return float((b - a) / DT)

    def steer(self, state: CarState) -> float:
        """Pure-pursuit steering angle towards the look-ahead point (module doc)."""
        if self.stop or self.arc[-1] < 1e-6:
            return 0.0
        s_near = self._nearest_arc(state.pose[:2])
        s_target = s_near + LOOKAHEAD_MIN + LOOKAHEAD_GAIN * state.v
        target = self._point_at(s_target)
        local = to_frame(target[None], state.pose)[0]
        ld = max(float(np.hypot(*local)), 1e-3)
        alpha = float(np.arctan2(local[1], local[0]))
        return float(np.arctan(2.0 * WHEELBASE * np.sin(alpha) / ld))

    def accel(self, state: CarState, t: float) -> float:
        return SPEED_GAIN * (self.target_speed(t) - state.v)

    def _point_at(self, s: float) -> np.ndarray:
        """Point at arc length s, extended straight past the last waypoint."""
        if s <= self.arc[-1]:
            return np.array([np.interp(s, self.arc, self.path[:, 0]), np.interp(s, self.arc, self.path[:, 1])])
        j = int(np.nonzero(np.diff(self.arc) > 1e-6)[0][-1])
        d = self.path[j + 1] - self.path[j]
        return self.path[-1] + d / np.linalg.norm(d) * (s - self.arc[-1])

    def _nearest_arc(self, xy: np.ndarray) -> float:
        best, best_d = 0.0, np.inf
        for j in range(len(self.path) - 1):
            a, b = self.path[j], self.path[j + 1]
            length = self.arc[j + 1] - self.arc[j]
            if length < 1e-9:
                continue
            u = (b - a) / length
            t = float(np.clip(np.dot(xy - a, u), 0.0, length))
            d = float(np.linalg.norm(xy - (a + t * u)))
            if d < best_d:
                best, best_d = self.arc[j] + t, d
        return best


def execute(state: CarState, plan: np.ndarray) -> list[CarState]:
    """Drive one key-frame interval (0.5 s) on `plan` made at `state`: the 5 states after each 0.1 s step."""
    tracker = PlanTracker(plan, state.pose)
    out = []
    for i in range(STEPS_PER_KEYFRAME):
        state = bicycle_step(state, tracker.accel(state, i * DT), tracker.steer(state))
        out.append(state)
    return out
