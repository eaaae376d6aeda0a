"""Ground truth as the reference protocols see it: every annotation of a sample (any category) and the
LIDAR_TOP pose, read from the devkit tables, so that each protocol can build its own GT in its own frame.

VAD, UniAD and SparseDrive express the ego trajectory and the obstacles in the current LIDAR_TOP frame
(their data converters: the future lidar *origins* moved into the current lidar frame through
`lidar2ego` and `ego2global`); the toolkit's records are in the rear-axle ego frame. `ProtocolSample`
keeps what the converters read: `lidar_to_global` = ego_pose(LIDAR_TOP sample_data) @
calibrated_sensor(LIDAR_TOP), and per annotation its category (name and its position in
category.json, which VAD's collision classes index), lidar / radar point counts and global box.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from rctad.data.records import SampleRecord
from rctad.geometry import invert_transform, make_transform, quat_to_yaw


@dataclass
class Annotation:
    """One sample_annotation in the global frame."""

    instance: str
    category: str               # nuScenes category name
    category_index: int         # position in category.json (VAD's `cat2idx`)
    detection_name: str | None  # devkit category_to_detection_name, None outside the 10 classes
    num_lidar_pts: int
    num_radar_pts: int
    center: np.ndarray          # (3,) global
    wlh: np.ndarray             # (3,) width, length, height
    yaw: float                  # global yaw of the box x-axis (its length)


@dataclass
class ProtocolSample:
    """One key frame: its token, its LIDAR_TOP pose and every annotation."""

    token: str
    lidar_to_global: np.ndarray  # (4, 4)
    annotations: list[Annotation] = field(default_factory=list)
    lidar_to_ego: np.ndarray = field(default_factory=lambda: np.eye(4))  # (4, 4) calibrated_sensor
    _by_instance: dict | None = field(default=None, repr=False)

    def annotation_of(self, instance: str) -> Annotation | None:
        """This sample's annotation of an instance (None where it is not annotated)."""
        if self._by_instance is None:
            self._by_instance = {a.instance: a for a in self.annotations}
        return self._by_instance.get(instance)


@dataclass
class ProtocolScene:
    """The key frames of one scene in order; `future(k, t)` is the sample t steps after k (or None)."""

    samples: list[ProtocolSample]

    def future(self, k: int, t: int) -> ProtocolSample | None:
        j = k + t
        return self.samples[j] if 0 <= j < len(self.samples) else None


def to_frame(points_global: np.ndarray, frame_to_global: np.ndarray) -> np.ndarray:
    """(N, 3) global points -> (N, 2) xy in the frame whose pose is `frame_to_global`."""
    g2f = invert_transform(frame_to_global)
    return (np.asarray(points_global, float).reshape(-1, 3) @ g2f[:3, :3].T + g2f[:3, 3])[:, :2]


def yaw_in_frame(yaw_global: float, frame_to_global: np.ndarray) -> float:
    """Global box yaw -> yaw about the frame's z axis (boxes are upright)."""
    frame_yaw = float(np.arctan2(frame_to_global[1, 0], frame_to_global[0, 0]))
    return float(np.arctan2(np.sin(yaw_global - frame_yaw), np.cos(yaw_global - frame_yaw)))


def ego_future_in_lidar(scene: ProtocolScene, k: int, steps: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """(steps, 2) future LIDAR_TOP origins in the lidar frame of sample k, (steps,) validity mask:
    the VAD / SparseDrive / UniAD converters' `gt_ego_fut_trajs` (cumulated), masked at the scene end."""
    cur = scene.samples[k]
    out, mask = np.zeros((steps, 2)), np.zeros(steps, dtype=bool)
    for t in range(1, steps + 1):
        fut = scene.future(k, t)
        if fut is not None:
            out[t - 1] = to_frame(fut.lidar_to_global[:3, 3], cur.lidar_to_global)[0]
            mask[t - 1] = True
    return out, mask


def load_scenes(records: Sequence[SampleRecord], dataroot, version: str) -> dict[str, ProtocolScene]:
    """Scene token -> ProtocolScene for the records' scenes (records in scene order, as `load_records`
    yields them), read through the devkit's tables."""
    from rctad.data.nusc import open_nuscenes
    nusc = open_nuscenes(dataroot, version)
    return scenes_from_nusc(nusc, records)


def scenes_from_nusc(nusc, records: Sequence[SampleRecord]) -> dict[str, ProtocolScene]:
    from nuscenes.eval.detection.utils import category_to_detection_name
    cat_index = {c["name"]: i for i, c in enumerate(nusc.category)}
    scenes: dict[str, ProtocolScene] = {}
    for rec in records:
        sample = nusc.get("sample", rec.token)
        sd = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
        cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        pose = nusc.get("ego_pose", sd["ego_pose_token"])
        l2e = make_transform(cs["rotation"], cs["translation"])
        anns = []
        for tok in sample["anns"]:
            a = nusc.get("sample_annotation", tok)
            anns.append(Annotation(a["instance_token"], a["category_name"], cat_index[a["category_name"]],
                                   category_to_detection_name(a["category_name"]), int(a["num_lidar_pts"]),
                                   int(a["num_radar_pts"]), np.asarray(a["translation"], float),
                                   np.asarray(a["size"], float), quat_to_yaw(a["rotation"])))
        ps = ProtocolSample(rec.token, make_transform(pose["rotation"], pose["translation"]) @ l2e, anns, l2e)
        scenes.setdefault(rec.scene_token, ProtocolScene([])).samples.append(ps)
    return scenes
