"""Just enough of a nuScenes dataroot for the figures: one sample's ego pose, cameras and GT boxes.

Reads the JSON tables directly (sample_data, ego_pose, calibrated_sensor, sensor, sample_annotation,
instance, category) rather than building the devkit's full `NuScenes` index; every table is loaded
only when needed. Rotations are [w, x, y, z] as in nuScenes; transforms follow rctad.geometry.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from rctad.geometry import make_transform, quat_to_yaw


@dataclass
class Camera:
    channel: str
    image: Path                 # absolute path of the key-frame JPEG
    intrinsic: np.ndarray       # (3, 3)
    cam_to_ego: np.ndarray      # (4, 4)
    ego_to_global: np.ndarray   # (4, 4) ego pose at this camera's timestamp


@dataclass
class Box:
    center: np.ndarray          # (3,) global
    wlh: np.ndarray             # (3,)
    yaw: float                  # global yaw
    name: str                   # category or detection name


@dataclass
class SampleView:
    token: str
    ego_to_global: np.ndarray   # (4, 4) from the LIDAR_TOP key frame (what the evaluators use)
    cameras: dict[str, Camera] = field(default_factory=dict)
    gt: list[Box] = field(default_factory=list)


class Dataroot:
    """Lazy access to `<dataroot>/<version>/*.json`."""

    def __init__(self, dataroot: str | Path, version: str):
        self.root = Path(dataroot)
        self.tables_dir = self.root / version

    @property
    def exists(self) -> bool:
        return (self.tables_dir / "sample_data.json").is_file()

    def _table(self, name: str) -> list[dict]:
        path = self.tables_dir / f"{name}.json"
        return json.loads(path.read_text()) if path.is_file() else []

    def _by_token(self, name: str) -> dict[str, dict]:
        return {r["token"]: r for r in self._table(name)}

    @cached_property
    def _sample_data(self) -> dict[str, list[dict]]:
        out: dict[str, list[dict]] = {}
        for r in self._table("sample_data"):
            if r.get("is_key_frame"):
                out.setdefault(r["sample_token"], []).append(r)
        return out

    @cached_property
    def _calib(self) -> dict[str, dict]:
        return self._by_token("calibrated_sensor")

    @cached_property
    def _sensor(self) -> dict[str, dict]:
        return self._by_token("sensor")

    @cached_property
    def _pose(self) -> dict[str, dict]:
        return self._by_token("ego_pose")

    @cached_property
    def _annotations(self) -> dict[str, list[dict]]:
        out: dict[str, list[dict]] = {}
        for r in self._table("sample_annotation"):
            out.setdefault(r["sample_token"], []).append(r)
        return out

    @cached_property
    def _category_of_instance(self) -> dict[str, str]:
        cats = self._by_token("category")
        return {i["token"]: cats.get(i["category_token"], {}).get("name", "?") for i in self._table("instance")}

    def sample(self, token: str) -> SampleView | None:
        """The key frame `token`: LIDAR_TOP ego pose, the cameras and the GT boxes; None if unknown."""
        records = self._sample_data.get(token)
        if not records:
            return None
        view = None
        cameras = {}
        for sd in records:
            calib = self._calib[sd["calibrated_sensor_token"]]
            channel = self._sensor.get(calib["sensor_token"], {}).get("channel", "")
            pose = self._pose[sd["ego_pose_token"]]
            ego_to_global = make_transform(pose["rotation"], pose["translation"])
            if channel == "LIDAR_TOP":
                view = SampleView(token, ego_to_global)
            elif channel.startswith("CAM"):
                cameras[channel] = Camera(channel, self.root / sd["filename"], np.asarray(calib["camera_intrinsic"]),
                                          make_transform(calib["rotation"], calib["translation"]), ego_to_global)
        if view is None:  # no lidar key frame: take the first camera's pose
            if not cameras:
                return None
            view = SampleView(token, next(iter(cameras.values())).ego_to_global)
        view.cameras = cameras
        cats = self._category_of_instance
        view.gt = [Box(np.asarray(a["translation"], float), np.asarray(a["size"], float), quat_to_yaw(a["rotation"]),
                       cats.get(a["instance_token"], "?")) for a in self._annotations.get(token, [])
                   if a.get("num_lidar_pts", 1) + a.get("num_radar_pts", 0) > 0]   # the boxes the devkit evaluates
        return view


def submission_boxes(boxes: list[dict], min_score: float) -> list[Box]:
    """Devkit submission boxes (global frame) scoring at least `min_score`."""
    out = []
    for b in boxes:
        score = b.get("detection_score", b.get("tracking_score", 0.0))
        if score >= min_score:
            out.append(Box(np.asarray(b["translation"], float), np.asarray(b["size"], float),
                           quat_to_yaw(b["rotation"]), b.get("detection_name", b.get("tracking_name", "?"))))
    return out
