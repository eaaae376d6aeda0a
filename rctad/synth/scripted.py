"""Motions of the scripted actors of the reacting world's events: speed targets over time, followed
with bounded acceleration, along a path with an optional lateral offset.

An actor here does not react (it is the cause the ego reacts to): its speed follows a target
v*(t) with acceleration in [-brake, accel], never above the path's curve limit (idm.allowed_speed),
integrated at 10 Hz and recorded at the 2 Hz key frames, like drive.py.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from rctad.synth.drive import KEYFRAME_DT, SUBSTEPS
from rctad.synth.idm import allowed_speed
from rctad.synth.paths import Path2D


def follow_speed(path: Path2D, s0: float, v_init: float, target: Callable[[float], float], n_steps: int,
                 accel: float = 1.5, brake: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """Arc length (T,) and speed (T,) at the key frames of an actor tracking target(t) m/s."""
    grid_s, grid_v = allowed_speed(path, 30.0, brake)
    s, v, dt = s0, v_init, KEYFRAME_DT / SUBSTEPS
    out_s, out_v = np.zeros(n_steps), np.zeros(n_steps)
    for step in range(n_steps * SUBSTEPS):
        t = step * dt
        if step % SUBSTEPS == 0:
            out_s[step // SUBSTEPS], out_v[step // SUBSTEPS] = s, v
        want = min(target(t), float(np.interp(s, grid_s, grid_v)))
        a = float(np.clip((want - v) / dt, -brake, accel))
        v_new = max(0.0, v + a * dt)
        s += 0.5 * (v + v_new) * dt
        v = v_new
    return out_s, out_v


def stop_and_go(cruise: float, t_brake: float, brake: float, dwell: float, resume: float) -> Callable[[float], float]:
    """v*(t): cruise, braking to a stop from t_brake, standing `dwell` s, then `resume` m/s."""
    t_stop = t_brake + cruise / brake

    def target(t: float) -> float:
        if t < t_brake:
            return cruise
        if t < t_stop + dwell:
            return max(0.0, cruise - brake * (t - t_brake))
        return resume
    return target


def steps(*pieces: tuple[float, float]) -> Callable[[float], float]:
    """v*(t) piecewise constant: pieces (t_from, v) in time order."""
    def target(t: float) -> float:
        v = pieces[0][1]
        for t_from, value in pieces:
            if t >= t_from:
                v = value
        return v
    return target


def smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def offset_poses(path: Path2D, s: np.ndarray, d: np.ndarray, dd_ds: np.ndarray | None = None) -> np.ndarray:
    """(T,) arc lengths and lateral offsets -> (T, 3) x, y, yaw; yaw turns by arctan(dd/ds)."""
    yaw = path.yaw(s)
    normal = np.stack([-np.sin(yaw), np.cos(yaw)], axis=1)
    xy = path.xy(s) + d[:, None] * normal
    slope = np.zeros_like(s) if dd_ds is None else dd_ds
    return np.concatenate([xy, (yaw + np.arctan(slope))[:, None]], axis=1)


def merge_offset(s: np.ndarray, s_start: float, length: float, d_from: float, d_to: float) -> tuple[np.ndarray, np.ndarray]:
    """Lateral offset (T,) moving from d_from to d_to over `length` m of arc length from s_start, and its slope."""
    x = (s - s_start) / length
    d = d_from + (d_to - d_from) * smoothstep(x)
    slope = np.where((x > 0) & (x < 1), (d_to - d_from) * 6 * x * (1 - x) / length, 0.0)
    return d, slope
