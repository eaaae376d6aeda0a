"""The car-following rule of the reacting world: the Intelligent Driver Model.

IDM (Treiber, Hennecke and Helbing, "Congested traffic states in empirical observations and
microscopic simulations", Phys. Rev. E 62, 2000):

    a = a_max * [1 - (v / v0)^delta - (s* / s)^2],   s* = s_0 + max(0, v T + v dv / (2 sqrt(a_max b)))

with v the speed, v0 the desired speed, s the bumper-to-bumper gap to the leader, dv = v - v_leader
the approach rate, T the time gap, s_0 the minimum (standstill) gap and b the comfortable braking.
Without a leader the last term is absent. We clamp the result to [-max_brake, a_max] (IDM itself is
unbounded when a leader appears close; real brakes are not) and never let the speed go negative.

The desired speed v0 along a path is the vehicle's cruise speed, lowered before curves so that the
lateral acceleration stays below `A_LAT` and the curve is reached at that speed with comfortable
braking (`allowed_speed`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rctad.synth.paths import Path2D

A_LAT = 2.0           # m/s^2, lateral acceleration bound in curves (as the old speed profiles)


@dataclass(frozen=True)
class IDMParams:
    time_gap: float = 1.5        # T, s
    min_gap: float = 2.5         # s_0, m (bumper to bumper, standing)
    max_accel: float = 1.5       # a_max, m/s^2
    comfort_brake: float = 2.0   # b, m/s^2
    max_brake: float = 6.0       # clamp, m/s^2 (an emergency stop on dry asphalt is about 8)
    delta: float = 4.0           # acceleration exponent


def idm_acceleration(v: float, v0: float, gap: float | None, dv: float, p: IDMParams) -> float:
    """IDM acceleration (module doc, Treiber et al. 2000), clamped to [-max_brake, max_accel].

    gap None: no leader (free road). A gap <= 0 (overlap) brakes at max_brake.
    """
    free = 1.0 - (max(v, 0.0) / max(v0, 0.1)) ** p.delta
    if gap is None:
        return float(np.clip(p.max_accel * free, -p.max_brake, p.max_accel))
    if gap <= 0.0:
        return -p.max_brake
    s_star = p.min_gap + max(0.0, v * p.time_gap + v * dv / (2.0 * np.sqrt(p.max_accel * p.comfort_brake)))
    return float(np.clip(p.max_accel * (free - (s_star / gap) ** 2), -p.max_brake, p.max_accel))


def interaction_term(v: float, gap: float, dv: float, p: IDMParams) -> float:
    """(s* / s)^2: how strongly the leader acts on the follower (0 = not at all, 1 = as strongly as the
    free-road term at standstill). Used to say whether a frame is "following" something."""
    s_star = p.min_gap + max(0.0, v * p.time_gap + v * dv / (2.0 * np.sqrt(p.max_accel * p.comfort_brake)))
    return (s_star / max(gap, 1e-3)) ** 2


def allowed_speed(path: Path2D, cruise: float, brake: float, ds: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Desired speed v0 along `path`: arc lengths (K,) every ds and speeds (K,).

    min(cruise, sqrt(A_LAT / curvature)), then lowered so that every later curve limit is reachable
    with deceleration `brake` (a backward pass over the path).
    """
    s = np.arange(0.0, path.length + ds, ds)
    v = np.minimum(cruise, np.sqrt(A_LAT / np.maximum(path.curvature(s), 1e-4)))
    for i in range(len(s) - 2, -1, -1):
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * brake * ds))
    return s, v
