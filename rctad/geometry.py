"""Frames, transforms and the BEV grid: the one place every module takes its conventions from.

Frames (nuScenes): global (map) frame; ego frame with x forward, y left, z up; camera frame with
x right, y down, z forward. Rotations are quaternions [w, x, y, z]. All labels the toolkit hands
to the model live in the *current ego frame*.

BEV grid: a square of side 2 * range metres centred on the ego, `hw = (H, W)` cells.
Row i runs along +x (forward) and column j along +y (left), both ascending:
    x(i) = -range + (i + 0.5) * range * 2 / H,   y(j) = -range + (j + 0.5) * range * 2 / W.
A BEV tensor is (..., C, H, W) with that indexing; `bev_to_image` flips it for display
(forward up, left on the left).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class EgoBox:
    """The ego car's footprint relative to its pose (the nuScenes ego pose is the rear axle): the
    SparseDrive collision box (4.084 m x 1.85 m) centred 0.5 m ahead of LIDAR_TOP, which sits 0.943 m
    ahead of the pose on the nuScenes rig (the planning metrics and the synthetic world both use it)."""
    length: float = 4.084
    width: float = 1.85
    center_offset: float = 0.5 + 0.943

    @property
    def front(self) -> float:
        return self.center_offset + self.length / 2

    @property
    def back(self) -> float:
        return self.center_offset - self.length / 2


EGO_BOX = EgoBox()


def quat_to_matrix(q) -> np.ndarray:
    """[w, x, y, z] -> 3x3 rotation matrix."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(r: np.ndarray) -> list[float]:
    """3x3 rotation matrix -> [w, x, y, z] with w >= 0."""
    r = np.asarray(r, dtype=np.float64)
    t = np.trace(r)
    if t > 0:
        s = np.sqrt(t + 1.0) * 2
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k]) * 2
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (r[k, j] - r[j, k]) / s
        q[i + 1] = 0.25 * s
        q[j + 1] = (r[j, i] + r[i, j]) / s
        q[k + 1] = (r[k, i] + r[i, k]) / s
    q = np.array(q)
    if q[0] < 0:
        q = -q
    return [float(v) for v in q / np.linalg.norm(q)]


def yaw_to_quat(yaw: float) -> list[float]:
    """Rotation about +z by yaw (radians) -> [w, x, y, z]."""
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


def quat_to_yaw(q) -> float:
    r = quat_to_matrix(q)
    return float(np.arctan2(r[1, 0], r[0, 0]))


def make_transform(rotation_quat, translation) -> np.ndarray:
    """4x4 homogeneous transform from a [w, x, y, z] quaternion and a translation."""
    t = np.eye(4)
    t[:3, :3] = quat_to_matrix(rotation_quat)
    t[:3, 3] = np.asarray(translation, dtype=np.float64)
    return t


def invert_transform(t: np.ndarray) -> np.ndarray:
    inv = np.eye(4)
    inv[:3, :3] = t[:3, :3].T
    inv[:3, 3] = -t[:3, :3].T @ t[:3, 3]
    return inv


def apply_transform(t: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(4, 4) @ (N, 3) -> (N, 3)."""
    points = np.asarray(points, dtype=np.float64)
    return points @ t[:3, :3].T + t[:3, 3]


def wrap_angle(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def box_corners(center, wlh, yaw) -> np.ndarray:
    """8 corners (8, 3) of a box; its x-axis runs along the length l (nuScenes convention).

    Order: the four bottom corners front-left, front-right, rear-right, rear-left (clockwise seen
    from above), then the four top ones in the same order.
    """
    w, l, h = wlh
    x = np.array([l, l, -l, -l, l, l, -l, -l]) / 2
    y = np.array([w, -w, -w, w, w, -w, -w, w]) / 2
    z = np.array([-h, -h, -h, -h, h, h, h, h]) / 2
    c, s = np.cos(yaw), np.sin(yaw)
    pts = np.stack([c * x - s * y, s * x + c * y, z], axis=1)
    return pts + np.asarray(center, dtype=np.float64)


def box_footprint(center_xy, wl, yaw) -> np.ndarray:
    """(4, 2) footprint polygon of a box of width w and length l, counter-clockwise."""
    w, l = wl
    x = np.array([l, -l, -l, l]) / 2
    y = np.array([w, w, -w, -w]) / 2
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * x - s * y, s * x + c * y], axis=1) + np.asarray(center_xy, dtype=np.float64)


def project_to_image(points_ego: np.ndarray, cam_to_ego: np.ndarray, intrinsic: np.ndarray):
    """Ego points (N, 3) -> pixel (N, 2) and depth (N,) in one camera (depth <= 0: behind)."""
    pts_cam = apply_transform(invert_transform(cam_to_ego), points_ego)
    depth = pts_cam[:, 2]
    uvw = pts_cam @ np.asarray(intrinsic, dtype=np.float64).T
    uv = uvw[:, :2] / np.maximum(uvw[:, 2:3], 1e-6)
    return uv, depth


@dataclass(frozen=True)
class BevGrid:
    """The square BEV grid of the module docstring."""

    range: float
    hw: tuple[int, int]

    @property
    def resolution(self) -> tuple[float, float]:
        """Metres per cell along x (rows) and y (columns)."""
        return 2 * self.range / self.hw[0], 2 * self.range / self.hw[1]

    def cell_centers(self) -> np.ndarray:
        """(H, W, 2) ego (x, y) of every cell centre."""
        rx, ry = self.resolution
        xs = -self.range + (np.arange(self.hw[0]) + 0.5) * rx
        ys = -self.range + (np.arange(self.hw[1]) + 0.5) * ry
        return np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1)

    def to_cell(self, xy: np.ndarray) -> np.ndarray:
        """Ego (N, 2) -> fractional (row, col) (N, 2); integer part is the cell index."""
        rx, ry = self.resolution
        xy = np.asarray(xy, dtype=np.float64)
        return np.stack([(xy[:, 0] + self.range) / rx, (xy[:, 1] + self.range) / ry], axis=1)

    def contains(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy)
        return (np.abs(xy[:, 0]) < self.range) & (np.abs(xy[:, 1]) < self.range)


def bev_to_image(bev: np.ndarray) -> np.ndarray:
    """(H, W, ...) BEV array (row = +x, col = +y) -> display array (forward up, left on the left)."""
    return bev[::-1, ::-1]


def relative_pose(ego_to_global_prev: np.ndarray, ego_to_global_cur: np.ndarray) -> np.ndarray:
    """4x4 transform taking points in the previous ego frame into the current ego frame."""
    return invert_transform(ego_to_global_cur) @ ego_to_global_prev
