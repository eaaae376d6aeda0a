"""The sensor rig: six cameras and LIDAR_TOP placed like the nuScenes car's.

Positions (m, ego frame: x forward, y left, z up) and yaws follow the nuScenes calibration; focal
lengths are 1266 px (809 px for the wider CAM_BACK) at 1600 x 900 and scale with the image width;
the principal point sits near the image centre as in nuScenes. The lidar frame is the nuScenes one:
rotated -90 degrees about z (x right, y forward).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rctad.config import CAMERAS
from rctad.geometry import make_transform, matrix_to_quat, yaw_to_quat

# channel: (x, y, z, yaw degrees, focal px at 1600 wide, principal point at 1600 x 900)
_CAMERA_SPECS = {
    "CAM_FRONT": (1.70, 0.016, 1.51, 0.0, 1266.4, (816.3, 491.5)),
    "CAM_FRONT_RIGHT": (1.55, -0.493, 1.50, -55.0, 1260.8, (807.9, 495.3)),
    "CAM_BACK_RIGHT": (1.04, -0.480, 1.56, -110.0, 1259.5, (807.4, 501.2)),
    "CAM_BACK": (0.03, 0.003, 1.58, 180.0, 809.2, (829.2, 481.8)),
    "CAM_BACK_LEFT": (1.05, 0.484, 1.56, 110.0, 1256.7, (817.8, 451.9)),
    "CAM_FRONT_LEFT": (1.52, 0.494, 1.51, 55.0, 1272.6, (826.6, 479.8)),
}
LIDAR_TRANSLATION = (0.943, 0.0, 1.84)
LIDAR_YAW = -np.pi / 2
# camera axes (x right, y down, z forward) expressed in a forward-looking ego orientation
_CAM_BASE = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class Camera:
    channel: str
    translation: tuple
    rotation: tuple             # [w, x, y, z], camera -> ego
    intrinsic: np.ndarray       # (3, 3)
    hw: tuple                   # (H, W)

    @property
    def cam_to_ego(self) -> np.ndarray:
        return make_transform(self.rotation, self.translation)


def _rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def cameras(image_hw: tuple[int, int]) -> list[Camera]:
    """The six cameras in CAMERAS order at image size (H, W)."""
    h, w = image_hw
    sx, sy = w / 1600.0, h / 900.0
    out = []
    for ch in CAMERAS:
        x, y, z, yaw, f, (cx, cy) = _CAMERA_SPECS[ch]
        rot = _rot_z(np.deg2rad(yaw)) @ _CAM_BASE
        k = np.array([[f * sx, 0.0, cx * sx], [0.0, f * sx, cy * sy], [0.0, 0.0, 1.0]])
        out.append(Camera(ch, (x, y, z), tuple(matrix_to_quat(rot)), k, (h, w)))
    return out


def lidar_calibration() -> tuple[tuple, list[float]]:
    """(translation, rotation [w, x, y, z]) of LIDAR_TOP in the ego frame."""
    return LIDAR_TRANSLATION, yaw_to_quat(LIDAR_YAW)


def lidar_to_ego() -> np.ndarray:
    t, q = lidar_calibration()
    return make_transform(q, t)
