"""The ego rollout of the pdm-open protocol: a plan becomes a 10 Hz state trajectory (linear interpolation
of its poses), which an LQR tracker follows on a kinematic bicycle model, as NAVSIM v1.1 simulates a
submitted trajectory before scoring it (autonomousvision/navsim, tag v1.1:
`navsim/evaluate/pdm_score.py` transform_trajectory / get_trajectory_as_array,
`pdm_planner/simulation/pdm_simulator.py`, `batch_lqr.py`, `batch_lqr_utils.py`,
`batch_kinematic_bicycle.py`). The parameters are NAVSIM's defaults (below); the vehicle is the
nuScenes ego (docs/protocols.md, "pdm-open"), not nuPlan's Pacifica.

State arrays are (..., 11) in NAVSIM's StateIndex order: x, y, heading, velocity x / y, acceleration
x / y, steering angle, steering rate, angular velocity, angular acceleration; rear axle, current ego
frame (x forward).
"""
from __future__ import annotations

import numpy as np

X, Y, HEADING, VX, VY, AX, AY, STEER, STEER_RATE, YAW_RATE, YAW_ACC = range(11)
STATE_SIZE = 11
DT = 0.1                       # simulation step [s] (NAVSIM proposal_sampling interval_length)
PLAN_DT = 0.5                  # planning.jsonl waypoint spacing [s] (2 Hz)
WHEEL_BASE = 2.588             # Renault Zoe (the nuScenes ego) [m]
# LQR tracker (BatchLQRTracker defaults)
Q_LON, R_LON = 10.0, 1.0
Q_LAT, R_LAT = np.diag([1.0, 10.0, 0.0]), 1.0
HORIZON = 10
JERK_PENALTY, CURVATURE_RATE_PENALTY, INITIAL_CURVATURE_PENALTY = 1e-4, 1e-2, 1e-10
STOP_GAIN, STOP_VELOCITY = 0.5, 0.2
# kinematic bicycle (BatchKinematicBicycleModel defaults)
MAX_STEER, ACCEL_TAU, STEER_TAU = np.pi / 3, 0.2, 0.05


def wrap(angle):
    """Angle(s) into [-pi, pi) (NAVSIM normalize_angle / nuPlan principal_value)."""
    return (np.asarray(angle, dtype=np.float64) + np.pi) % (2 * np.pi) - np.pi


def plan_poses(plan_xy: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """(T, 2) waypoints, (T,) headings -> (T + 1, 3) poses, the current pose (0, 0, 0) first."""
    poses = np.zeros((len(plan_xy) + 1, 3))
    poses[1:, :2], poses[1:, 2] = plan_xy, heading
    return poses


def interpolate_poses(poses: np.ndarray, dt_in: float = PLAN_DT, dt_out: float = DT) -> np.ndarray:
    """(T + 1, 3) poses at dt_in -> (N + 1, STATE_SIZE) states at dt_out, N = T * dt_in / dt_out: x, y
    linear in time, heading linear after unwrapping (nuPlan InterpolatedTrajectory); velocities and
    accelerations zero, as NAVSIM's transform_trajectory leaves them (the tracker ignores them)."""
    t_in = np.arange(len(poses)) * dt_in
    n = int(round(t_in[-1] / dt_out))
    t_out = np.arange(n + 1) * dt_out
    states = np.zeros((n + 1, STATE_SIZE))
    states[:, X] = np.interp(t_out, t_in, poses[:, 0])
    states[:, Y] = np.interp(t_out, t_in, poses[:, 1])
    states[:, HEADING] = wrap(np.interp(t_out, t_in, np.unwrap(poses[:, 2])))
    return states


def _profile(initial: np.ndarray, derivatives: np.ndarray, dt: float) -> np.ndarray:
    """(B,), (B, M) -> (B, M + 1): the initial value followed by its Euler integrals."""
    return initial[:, None] + np.pad(np.cumsum(derivatives * dt, axis=-1), [(0, 0), (1, 0)])


def _fit_velocity(xy_disp: np.ndarray, headings: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(B, M, 2) displacements, (B, M) headings -> v0 (B,), accelerations (B, M - 1): the jerk-penalised
    least squares of batch_lqr_utils._fit_initial_velocity_and_acceleration_profile."""
    b, m = headings.shape
    y = xy_disp.reshape(b, -1)  # (B, 2M)
    col = np.zeros((b, 2 * m))
    col[:, 0::2], col[:, 1::2] = np.cos(headings), np.sin(headings)
    a = np.repeat(col[..., None] * dt ** 2, m, axis=2)  # (B, 2M, M)
    a[..., 0] = col * dt
    upper = np.repeat(np.triu(np.ones((m, m), dtype=bool), k=1), 2, axis=0)
    a[:, upper] = 0.0
    band = np.zeros((m - 2, m - 1))
    band[:, 1:] += np.eye(m - 2)
    band[:, :-1] -= np.eye(m - 2)
    r = np.concatenate([np.zeros((m - 2, 1)), band], axis=1)  # (M - 2, M)
    at = a.transpose(0, 2, 1)
    x = np.einsum("bij,bj->bi", np.linalg.pinv(at @ a + JERK_PENALTY * (r.T @ r)) @ at, y)
    return x[:, 0], x[:, 1:]


def _fit_curvature(heading_disp: np.ndarray, velocity: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(B, M) heading displacements, (B, M) velocities -> curvature0 (B,), curvature rates (B, M - 1):
    batch_lqr_utils._fit_initial_curvature_and_curvature_rate_profile."""
    b, m = heading_disp.shape
    a = np.repeat(np.tri(m)[None], b, axis=0)
    a[:, :, 0] = velocity * dt
    a[:, 1:, 1:] *= (velocity * dt ** 2)[:, 1:, None]
    q = CURVATURE_RATE_PENALTY * np.eye(m)
    q[0, 0] = INITIAL_CURVATURE_PENALTY
    at = a.transpose(0, 2, 1)
    x = np.einsum("bij,bj->bi", np.linalg.pinv(at @ a + q) @ at, heading_disp)
    return x[:, 0], x[:, 1:]


def reference_profiles(poses: np.ndarray, dt: float = DT) -> tuple[np.ndarray, np.ndarray]:
    """(B, N + 1, 3) reference poses -> velocity (B, N) and curvature (B, N) profiles
    (get_velocity_curvature_profiles_with_derivatives_from_poses)."""
    diff = np.diff(poses, axis=1)
    v0, acc = _fit_velocity(diff[..., :2], poses[:, :-1, 2], dt)
    velocity = _profile(v0, acc, dt)
    k0, k_rate = _fit_curvature(wrap(diff[..., 2]), velocity, dt)
    return velocity, _profile(k0, k_rate, dt)


def _lateral_command(lat_state: np.ndarray, velocity: np.ndarray, curvature: np.ndarray, dt: float) -> np.ndarray:
    """(B, 3) lateral error / heading error / steering, (B, H) velocities and curvatures -> (B,)
    steering rate: the one-step LQR of BatchLQRTracker._lateral_lqr_controller."""
    b = len(lat_state)
    a, bm, g = np.tile(np.eye(3), (b, 1, 1)), np.zeros((b, 3, 1)), np.zeros((b, 3))
    u = np.zeros((3, 1))
    u[2] = dt
    for k in range(HORIZON):
        step = np.tile(np.eye(3), (b, 1, 1))
        step[:, 0, 1] = velocity[:, k] * dt
        step[:, 1, 2] = velocity[:, k] * dt / WHEEL_BASE
        affine = np.zeros((b, 3))
        affine[:, 1] = -velocity[:, k] * curvature[:, k] * dt
        a, bm, g = step @ a, step @ bm + u, np.einsum("bij,bj->bi", step, g) + affine
    err = np.einsum("bij,bj->bi", a, lat_state) + g
    err[:, 1:] = np.arctan2(np.sin(err[:, 1:]), np.cos(err[:, 1:]))
    bt_q = bm.transpose(0, 2, 1) @ Q_LAT  # (B, 1, 3)
    inv = -1.0 / (np.einsum("bij,bji->bi", bt_q, bm) + R_LAT)  # (B, 1)
    return (inv * np.einsum("bij,bj->bi", bt_q, err))[:, 0]


def track(reference: np.ndarray, profiles, index: int, state: np.ndarray, dt: float = DT) -> np.ndarray:
    """One BatchLQRTracker.track_trajectory call: (B, N + 1, 11) reference, its profiles, the step index,
    (B, 11) current states -> (B, 2) commands (acceleration, steering rate)."""
    velocity, curvature = profiles
    b, n = velocity.shape
    ref = reference[:, index]
    dx, dy = state[:, X] - ref[:, X], state[:, Y] - ref[:, Y]
    lat = np.stack([-dx * np.sin(ref[:, HEADING]) + dy * np.cos(ref[:, HEADING]),
                    wrap(state[:, HEADING] - ref[:, HEADING]), state[:, STEER]], axis=-1)
    v0 = state[:, VX]
    r_idx = min(index + HORIZON, n - 1)
    v_ref = velocity[:, r_idx]
    k_ref = np.zeros((b, HORIZON))
    k_ref[:, : r_idx - index] = curvature[:, index:r_idx]
    if r_idx - index < HORIZON:
        k_ref[:, r_idx - index:] = curvature[:, r_idx, None]
    cmd = np.zeros((b, 2))
    stop = (v_ref <= STOP_VELOCITY) & (v0 <= STOP_VELOCITY)
    cmd[stop, 0] = -STOP_GAIN * (v0[stop] - v_ref[stop])
    go = ~stop
    lever = HORIZON * dt
    cmd[go, 0] = -1.0 / (lever * Q_LON * lever + R_LON) * lever * Q_LON * (v0[go] - v_ref[go])
    v_prof = _profile(v0[go], np.repeat(cmd[go, 0:1], HORIZON, axis=1), dt)[:, :HORIZON]
    if go.any():
        cmd[go, 1] = _lateral_command(lat[go], v_prof, k_ref[go], dt)
    return cmd


def propagate(state: np.ndarray, cmd: np.ndarray, dt: float = DT) -> np.ndarray:
    """(B, 11) states, (B, 2) commands -> (B, 11) states dt later (BatchKinematicBicycleModel.propagate_state:
    first-order lag on acceleration and steering, then Euler integration of the rear-axle bicycle)."""
    accel = dt / (dt + ACCEL_TAU) * (cmd[:, 0] - state[:, AX]) + state[:, AX]
    ideal_steer = dt * cmd[:, 1] + state[:, STEER]
    steer = dt / (dt + STEER_TAU) * (ideal_steer - state[:, STEER]) + state[:, STEER]
    steer_rate = (steer - state[:, STEER]) / dt
    v = state[:, VX]
    out = state.copy()
    out[:, X] = state[:, X] + v * np.cos(state[:, HEADING]) * dt
    out[:, Y] = state[:, Y] + v * np.sin(state[:, HEADING]) * dt
    out[:, HEADING] = wrap(state[:, HEADING] + v * np.tan(state[:, STEER]) / WHEEL_BASE * dt)
    out[:, VX] = v + accel * dt
    out[:, VY] = 0.0
    out[:, STEER] = np.clip(state[:, STEER] + steer_rate * dt, -MAX_STEER, MAX_STEER)
    out[:, YAW_RATE] = out[:, VX] * np.tan(out[:, STEER]) / WHEEL_BASE
    out[:, AX], out[:, AY] = accel, 0.0
    out[:, YAW_ACC] = (out[:, YAW_RATE] - state[:, YAW_RATE]) / dt
    out[:, STEER_RATE] = steer_rate
    return out


def simulate(reference: np.ndarray, initial: np.ndarray, dt: float = DT) -> np.ndarray:
    """(B, N + 1, 11) reference states, (11,) initial ego state -> (B, N + 1, 11) simulated states
    (PDMSimulator.simulate_proposals)."""
    profiles = reference_profiles(reference[..., :3], dt)
    out = np.zeros_like(reference)
    out[:, 0] = initial
    for k in range(1, reference.shape[1]):
        out[:, k] = propagate(out[:, k - 1], track(reference, profiles, k - 1, out[:, k - 1], dt), dt)
    return out
