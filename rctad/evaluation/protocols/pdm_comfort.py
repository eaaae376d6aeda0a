"""Comfort (C) of the pdm-open protocol: the six within-bound tests of NAVSIM v1.1
`pdm_planner/scoring/pdm_comfort_metrics.py` (nuPlan's comfort bounds) on the simulated states,
with the reference's Savitzky-Golay windows, including where a keyword it passes is not used: the
acceleration filter keeps its window of 8 inside the jerk metric, and both yaw metrics differentiate
with a window of 5. A bound is strict: a value equal to it fails.
"""
from __future__ import annotations

import numpy as np
from scipy.signal import savgol_filter

from rctad.evaluation.protocols.pdm_sim import AX, AY, HEADING

MAX_ABS_JERK = 8.37         # [m/s^3] magnitude of the acceleration's derivative
MAX_ABS_LAT_ACCEL = 4.89    # [m/s^2]
MAX_LON_ACCEL, MIN_LON_ACCEL = 2.40, -4.05  # [m/s^2]
MAX_ABS_YAW_ACCEL = 1.93    # [rad/s^2]
MAX_ABS_LON_JERK = 4.13     # [m/s^3]
MAX_ABS_YAW_RATE = 0.95     # [rad/s]


def _acceleration(states: np.ndarray, which: str, window: int = 8) -> np.ndarray:
    """(B, T, 11) -> (B, T) smoothed acceleration: "x", "y" or "magnitude" (_extract_ego_acceleration)."""
    if which == "magnitude":
        acc = np.hypot(states[..., AX], states[..., AY])
    else:
        acc = states[..., AX if which == "x" else AY]
    acc = savgol_filter(acc, polyorder=2, window_length=min(window, acc.shape[-1]), axis=-1)
    return np.round(acc, 8)


def _derivative(y: np.ndarray, dt: float, window: int = 5, poly: int = 2, order: int = 1) -> np.ndarray:
    """Savitzky-Golay derivative along the last axis (_approximate_derivatives)."""
    return savgol_filter(y, polyorder=poly, window_length=min(window, y.shape[-1]), deriv=order, delta=dt, axis=-1)


def _jerk(states: np.ndarray, which: str, dt: float) -> np.ndarray:
    """(B, T, 11) -> (B, T) jerk of the 8-window acceleration, differentiated over the whole horizon."""
    return np.round(_derivative(_acceleration(states, which), dt, window=states.shape[1]), 8)


def _yaw_derivative(states: np.ndarray, dt: float, order: int, poly: int) -> np.ndarray:
    """(B, T, 11) -> (B, T) yaw rate (order 1) or yaw acceleration (order 2) of the unwrapped heading."""
    heading = states[..., HEADING]
    adjust = np.zeros_like(heading)
    adjust[..., 1:] = np.cumsum(np.round(np.diff(heading, axis=-1) / (2 * np.pi)), axis=-1)
    return np.round(_derivative(heading - 2 * np.pi * adjust, dt, poly=poly, order=order), 8)


def within(values: np.ndarray, low: float, high: float) -> np.ndarray:
    """(B, T) -> (B,) every value strictly inside (low, high) (_within_bound)."""
    return np.all((values > low) & (values < high), axis=-1)


def comfort_tests(states: np.ndarray, dt: float) -> dict[str, np.ndarray]:
    """(B, T, 11) simulated states -> the six tests, each (B,) bool (ego_is_comfortable)."""
    return {
        "lon_acceleration": within(_acceleration(states, "x", states.shape[1]), MIN_LON_ACCEL, MAX_LON_ACCEL),
        "lat_acceleration": within(_acceleration(states, "y", states.shape[1]), -MAX_ABS_LAT_ACCEL, MAX_ABS_LAT_ACCEL),
        "jerk": within(_jerk(states, "magnitude", dt), -MAX_ABS_JERK, MAX_ABS_JERK),
        "lon_jerk": within(_jerk(states, "x", dt), -MAX_ABS_LON_JERK, MAX_ABS_LON_JERK),
        "yaw_acceleration": within(_yaw_derivative(states, dt, 2, 3), -MAX_ABS_YAW_ACCEL, MAX_ABS_YAW_ACCEL),
        "yaw_rate": within(_yaw_derivative(states, dt, 1, 2), -MAX_ABS_YAW_RATE, MAX_ABS_YAW_RATE),
    }


def is_comfortable(states: np.ndarray, dt: float) -> np.ndarray:
    """(B, T, 11) -> (B,) float: 1 where all six tests pass."""
    return np.all(np.stack(list(comfort_tests(states, dt).values()), axis=-1), axis=-1).astype(float)
