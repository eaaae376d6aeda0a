"""Typed records: one `SampleRecord` per nuScenes key frame, every label in that sample's ego frame.

These are what `rctad.data` builds from any dataroot (real nuScenes or `rctad synth` output) and
what the evaluation code reads as ground truth. Arrays are numpy; shapes in the field comments.
Camera order everywhere is `rctad.config.CAMERAS`; class indices follow `DETECTION_CLASSES`,
`SEG_CLASSES` and `MAP_CLASSES`; commands follow `COMMANDS` (0 right, 1 left, 2 straight).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Boxes:
    """GT boxes of one sample in its ego frame (N boxes)."""

    center: np.ndarray          # (N, 3) x, y, z (m)
    wlh: np.ndarray             # (N, 3) width, length, height (m)
    yaw: np.ndarray             # (N,) radians about +z, 0 = facing +x
    velocity: np.ndarray        # (N, 2) vx, vy (m/s) in the ego frame; NaN where unknown
    label: np.ndarray           # (N,) int index into DETECTION_CLASSES
    instance: list[str]         # (N,) instance tokens (tracking identity)
    num_pts: np.ndarray         # (N,) lidar + radar points inside (0: not evaluated by the devkit)
    attribute: list[str]        # (N,) attribute name or "" where none

    def __len__(self) -> int:
        return len(self.label)

    @staticmethod
    def empty() -> "Boxes":
        z = np.zeros((0, 3))
        return Boxes(z, z.copy(), np.zeros(0), np.zeros((0, 2)), np.zeros(0, dtype=np.int64), [], np.zeros(0, dtype=np.int64), [])


@dataclass
class SampleRecord:
    token: str
    scene_token: str
    scene_name: str
    index_in_scene: int         # 0 for the first key frame of its scene
    timestamp: int              # microseconds
    location: str
    cam_paths: list[str]        # (6,) paths relative to the dataroot, CAMERAS order
    intrinsics: np.ndarray      # (6, 3, 3) at the stored image size
    cam_to_ego: np.ndarray      # (6, 4, 4)
    image_hw: tuple[int, int]   # stored JPEG size (H, W)
    ego_to_global: np.ndarray   # (4, 4)
    boxes: Boxes
    agent_future: np.ndarray    # (N, T_mot, 2) future centres of each box in this ego frame
    agent_future_mask: np.ndarray  # (N, T_mot) bool, False where the instance is not annotated
    ego_future: np.ndarray      # (T_plan, 2) future ego positions in this ego frame
    ego_future_mask: np.ndarray  # (T_plan,) bool, False past the end of the scene
    ego_history: np.ndarray     # (T_p2p, 2) past ego positions in this ego frame, oldest first
    ego_history_mask: np.ndarray  # (T_p2p,) bool, False before the start of the scene
    command: int                # index into COMMANDS, from the GT future (metrics.md rule)
    polylines: dict[str, list[np.ndarray]] = field(default_factory=dict)  # class -> [(P, 2)], P = map_points
    future_boxes: list[Boxes] = field(default_factory=list)  # boxes of the next T_plan samples, in this ego frame (collision GT)
    seg: np.ndarray | None = None  # (len(SEG_CLASSES), Hb, Wb) bool BEV masks on the DataConfig grid (geometry.BevGrid)
