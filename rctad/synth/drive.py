"""One vehicle driven along its route by the car-following rule (idm.py), reacting to what is ahead.

The vehicle moves along a route path with a lateral offset d (left positive) that is 0 in its own
lane and +-LANE_W while it passes a blocked lane. It is simulated at 10 Hz and recorded at the 2 Hz
key frames. Everything else in the scene is an `Obstacle`: its footprint on the route path over the
key frames (frenet.footprint_bounds), linearly interpolated between them. At each step the leader is
the nearest obstacle whose footprint overlaps the vehicle's corridor (its width plus a margin around
its current offset) and lies ahead of its front bumper; the gap is bumper to bumper along the path.

A driver with a `sees` function reacts only to obstacles it can see at the last key frame (the ego:
within sensing range and not hidden behind a building, events.py). A driver allowed to change lanes
(`lane_offset` set: the ego) passes a standing obstacle when the next lane is clear from 25 m behind
it to 15 m past the obstacle for the next 6 s, over at most LANE_CHANGE_LENGTH metres each way (never
more than the gap, so the offset is complete before the front bumper reaches the obstacle), and
otherwise waits STANDOFF metres farther back than the standstill gap, and passes when the lane clears.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from rctad.synth.idm import IDMParams, allowed_speed, idm_acceleration, interaction_term
from rctad.synth.paths import Path2D

KEYFRAME_DT = 0.5
SUBSTEPS = 5                     # 10 Hz simulation
LANE_CHANGE_LENGTH = 25.0        # m of arc length for one lateral move (shorter when starting close)
MIN_CHANGE_LENGTH = 10.0
STANDOFF = 8.0                   # m: a driver that may pass waits this much farther back than s_0
PASS_CLEARANCE = 6.0             # m past the passed obstacle before moving back
STANDING = 0.3                   # m/s: an obstacle this slow over the whole horizon is "standing"


@dataclass
class Obstacle:
    index: int                   # agent index in the scene (-1: the ego)
    bounds: np.ndarray           # (T, 4) s_min, s_max, l_min, l_max on the driver's path (+-inf: far away)
    speed: np.ndarray            # (T,) its speed along the path, m/s
    margin: float = 0.3          # lateral margin added to the corridor (pedestrians: more)
    standing: bool = False       # never moves over the scene: may be passed by a lane change


@dataclass
class Vehicle:
    path: Path2D
    s0: float
    v0: float
    cruise: float
    front: float                 # m from the pose to the front bumper along the heading
    back: float                  # m from the pose to the rear bumper (negative: behind)
    half_width: float
    lane_offset: float | None = None   # +-LANE_W: the side it may pass on; None: never changes lane
    lane_ends: tuple = ()        # arc lengths where its lanes end: a pass must be over before the next one
    params: IDMParams = field(default_factory=IDMParams)


@dataclass
class Driven:
    s: np.ndarray                # (T,) arc length at the key frames
    d: np.ndarray                # (T,) lateral offset, m
    dd_ds: np.ndarray            # (T,) slope of the offset (heading change = arctan(dd_ds))
    v: np.ndarray                # (T,) speed, m/s
    cause: np.ndarray            # (T,) obstacle index (Obstacle.index) acting on it, -1 none
    gap: np.ndarray              # (T,) gap to that obstacle, m (inf without)
    pull: np.ndarray             # (T,) IDM interaction term (s*/s)^2 of the leader (0 without)
    passing: np.ndarray          # (T,) index of the obstacle being passed by a lane change, -1 none


def _smooth(x: np.ndarray | float) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _smooth_slope(x: float) -> float:
    return 6.0 * x * (1.0 - x) if 0.0 < x < 1.0 else 0.0


@dataclass
class _Manoeuvre:
    """A pass of obstacle `target`: out to `offset` over `length` m from s_out, back over
    LANE_CHANGE_LENGTH from s_back (inf until decided)."""
    offset: float
    s_out: float
    target: int
    length: float
    s_back: float = np.inf

    def d(self, s: float) -> float:
        return self.offset * float(_smooth((s - self.s_out) / self.length)
                                   - _smooth((s - self.s_back) / LANE_CHANGE_LENGTH))

    def slope(self, s: float) -> float:
        return self.offset * (_smooth_slope((s - self.s_out) / self.length) / self.length
                              - _smooth_slope((s - self.s_back) / LANE_CHANGE_LENGTH) / LANE_CHANGE_LENGTH)

    def done(self, s: float) -> bool:
        return s >= self.s_back + LANE_CHANGE_LENGTH


def _at(arr: np.ndarray, k: float) -> np.ndarray:
    """Linear interpolation of (K, T, ...) key-frame values at fractional key frame k -> (K, ...)."""
    i = min(int(k), arr.shape[1] - 1)
    j = min(i + 1, arr.shape[1] - 1)
    f = k - i if j > i else 0.0
    a, b = arr[:, i], arr[:, j]
    with np.errstate(invalid="ignore"):
        out = a + f * (b - a)
    return np.where(np.isfinite(a) & np.isfinite(b), out, np.where(np.isfinite(a), b, a))


def _lane_clear(obstacles: list[Obstacle], offset: float, s_from: float, s_to: float, k0: int, half: float,
                skip: int) -> bool:
    """No obstacle but `skip` overlaps the lane at `offset` between s_from and s_to over the next 6 s."""
    k1 = k0 + int(6.0 / KEYFRAME_DT) + 1
    for ob in obstacles:
        if ob.index == skip:
            continue
        b = ob.bounds[k0:k1]
        lat = (b[:, 3] > offset - half) & (b[:, 2] < offset + half)
        lon = (b[:, 1] > s_from) & (b[:, 0] < s_to)
        if np.any(lat & lon):
            return False
    return True


def drive(car: Vehicle, obstacles: list[Obstacle], n_steps: int,
          sees: Callable[[float, float, int], np.ndarray] | None = None) -> Driven:
    """Simulate `car` over n_steps key frames (module doc). sees(s, d, k) -> (K,) bool per obstacle."""
    p = car.params
    grid_s, grid_v = allowed_speed(car.path, car.cruise, p.comfort_brake)
    B = np.stack([ob.bounds for ob in obstacles]) if obstacles else np.zeros((0, n_steps, 4))   # (K, T, 4)
    V = np.stack([ob.speed for ob in obstacles])[..., None] if obstacles else np.zeros((0, n_steps, 1))
    margins = np.array([ob.margin for ob in obstacles])
    ids = np.array([ob.index for ob in obstacles], dtype=int)
    s, v, man = car.s0, car.v0, None
    out = {key: np.zeros(n_steps) for key in ("s", "d", "dd_ds", "v", "gap", "pull")}
    cause, passing = np.full(n_steps, -1), np.full(n_steps, -1)
    visible = np.ones(len(obstacles), bool)
    dt = KEYFRAME_DT / SUBSTEPS
    for step in range(n_steps * SUBSTEPS):
        k = step / SUBSTEPS
        d = man.d(s) if man else 0.0
        if step % SUBSTEPS == 0 and sees is not None and len(obstacles):
            visible = sees(s, d, int(k))
        bt, vt = _at(B, k), _at(V, k)[:, 0]
        corridor = car.half_width + margins
        relevant = (visible & (bt[:, 3] > d - corridor) & (bt[:, 2] < d + corridor)
                    & (bt[:, 1] > s + car.front - 0.2) & (bt[:, 0] > s + car.back))
        if man is not None:
            relevant &= ids != man.target                     # steering around it
        gaps = np.where(relevant, bt[:, 0] - (s + car.front), np.inf)
        lead = int(np.argmin(gaps)) if len(gaps) and np.isfinite(gaps.min()) else -1
        gap = float(gaps[lead]) if lead >= 0 else None
        dv = v - float(vt[lead]) if lead >= 0 else 0.0
        man = _plan_pass(car, obstacles, man, lead, gap, s, int(k))
        if man is not None and lead >= 0 and ids[lead] == man.target:
            lead, gap, dv = -1, None, 0.0                     # the pass starts at this step
        if step % SUBSTEPS == 0:
            i = step // SUBSTEPS
            out["s"][i], out["d"][i], out["v"][i] = s, d, v
            out["dd_ds"][i] = man.slope(s) if man else 0.0
            out["gap"][i] = gap if gap is not None else np.inf
            out["pull"][i] = interaction_term(v, gap, dv, p) if gap is not None else 0.0
            cause[i] = ids[lead] if lead >= 0 else -1
            passing[i] = man.target if man and s < man.s_back + LANE_CHANGE_LENGTH else -1
        v0 = float(np.interp(s, grid_s, grid_v))
        waits = car.lane_offset is not None and lead >= 0 and obstacles[lead].standing
        a = idm_acceleration(v, v0, None if gap is None else gap - STANDOFF * waits, dv, p)
        v_new = max(0.0, v + a * dt)
        s += 0.5 * (v + v_new) * dt
        v = v_new
        if man and man.done(s):
            man = None
    return Driven(out["s"], out["d"], out["dd_ds"], out["v"], cause, out["gap"], out["pull"], passing)


def _plan_pass(car: Vehicle, obstacles: list[Obstacle], man: _Manoeuvre | None, lead: int, gap: float | None,
               s: float, k: int) -> _Manoeuvre | None:
    """Start a pass of a standing leader when the next lane is clear; decide when to move back."""
    if car.lane_offset is None:
        return man
    half = car.half_width + 0.3
    if man is None:
        if lead < 0 or not obstacles[lead].standing or gap is None or gap > 30.0:
            return None
        ob = obstacles[lead]
        s_obs_end = float(ob.bounds[k, 1])
        room = s_obs_end + PASS_CLEARANCE + LANE_CHANGE_LENGTH
        lane_end = next((e for e in car.lane_ends if e >= s_obs_end), np.inf)
        if room > lane_end:
            return None
        if gap < MIN_CHANGE_LENGTH - 0.5:
            return None
        if _lane_clear(obstacles, car.lane_offset, s - 25.0, s_obs_end + 15.0, k, half, ob.index):
            return _Manoeuvre(car.lane_offset, s, ob.index, float(np.clip(gap, MIN_CHANGE_LENGTH, LANE_CHANGE_LENGTH)))
        return None
    if np.isinf(man.s_back):
        target = next(ob for ob in obstacles if ob.index == man.target)
        if s + car.back > float(target.bounds[k, 1]) + PASS_CLEARANCE:
            man.s_back = s
    return man
