"""What one exported (type, severity) folder does to a frame's six camera images.

Two kinds of target, both deterministic in (seed, scene, frame, camera):

- `ScheduleTarget`: one of our types (or a family) at our severities 1..5 with our frame and
  camera schedules (`schedule.Schedule`, applied by `faults.apply_to_frame`, both stages, as the
  loader applies them, but on the stored-size images). Folder `<type>/<severity>`.
- `NuScenesCTarget`: one of RoboBEV's 8 types at easy / mid / hard with RoboBEV's parameters and
  camera / frame rules (`nuscenes_c`). Folder `<Type>/<level>`, as nuScenes-C.

`deliver(images, scene, frame, num_frames, previous)` returns (images, corrupted flags, applied)
where `applied[cam]` is (type, severity label) for a corrupted camera and None for a clean one.
Both apply their faults through `faults.apply_to_frame`: a target answers `hit(scene, frame, camera,
num_frames)` (a `Schedule` for ours, `NuScenesCTarget.hit` for RoboBEV's rules).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from . import nuscenes_c
from .faults import STAGES, Frame, Hit, apply_to_frame, record_faults
from .schedule import Schedule, pixel_seed_of


class ScheduleTarget:
    def __init__(self, schedule: Schedule):
        self.schedule = schedule
        self.folder = schedule.type.replace(",", "+")
        self.level = str(schedule.severity).replace(":", "-")

    def describe(self) -> dict:
        return {"kind": "schedule", **self.schedule.describe(), "seed": self.schedule.seed}

    def any_corrupted(self, scene: str, frame: int, num_frames: int) -> bool:
        return any(self.schedule.decide(scene, frame, c, num_frames) is not None
                   for c in range(len(self.schedule.camera_names)))

    @property
    def perturbs_calibration(self) -> bool:
        """True where the schedule can pick a calibration fault (`extrinsic`; the export then writes tables)."""
        return "calibration" in self.schedule.acts_on()

    def record_faults(self, scene: str, frame: int, num_frames: int) -> list:
        """Per camera the record fault (timing / calibration: lag, extrinsic) or None (`faults.record_faults`)."""
        if not self.schedule.has_record_faults():
            return [None] * len(self.schedule.camera_names)
        return record_faults(self.schedule, scene, frame, num_frames)

    def deliver(self, images: list, scene: str, frame: int, num_frames: int, previous: Optional[list]):
        """Both stages on the frame: pixel faults change the images; a record fault's camera keeps its image
        here (the export's links / tables carry it) and is flagged with it."""
        start = Frame.of(scene, frame, num_frames, len(self.schedule.camera_names), images, previous)
        done = apply_to_frame(start, self.schedule, STAGES)
        applied = [None if a is None else (a[0], str(a[1])) for a in done.applied]
        return done.images, done.corrupted, applied


class NuScenesCTarget:
    def __init__(self, folder: str, level: str, seed: int = 0):
        self.spec = nuscenes_c.get(folder)
        self.folder, self.level, self.seed = folder, level, int(seed)
        self.param = self.spec.param(level)
        self.crashed = nuscenes_c.crashed_cameras(folder, level, seed) if self.spec.rule == "crash" else None
        self.fault = NuScenesCFault(self.spec, self.param)

    def describe(self) -> dict:
        d = {"kind": "nuscenes-c", "type": self.folder, "severity": self.level,
             "robobev_severity": self.spec.severities[nuscenes_c.level_index(self.level)],
             "parameter": self.param, "seed": self.seed}
        if self.crashed is not None:
            d["crashed_cameras"] = sorted(self.crashed)
        return d

    def any_corrupted(self, scene: str, frame: int, num_frames: int) -> bool:
        return self.crashed is None or bool(self.crashed)

    def hit(self, scene: str, frame: int, camera: int, num_frames: int) -> Optional[Hit]:
        """Every camera of every frame (Camera Crash: its cameras), the type at this level, the per-image seed."""
        if self.crashed is not None and camera not in self.crashed:
            return None
        return Hit(self.fault, self.level, pixel_seed_of(self.seed, scene, frame, camera))

    def deliver(self, images: list, scene: str, frame: int, num_frames: int, previous: Optional[list]):
        """The pixel stage of `faults.apply_to_frame` (RoboBEV's types use no previous frame)."""
        done = apply_to_frame(Frame.of(scene, frame, num_frames, nuscenes_c.NUM_CAMERAS, images), self, ("pixels",))
        return done.images, done.corrupted, list(done.applied)


@dataclass(frozen=True)
class NuScenesCFault:
    """One nuScenes-C type at one level as a pixel fault of `faults.apply_to_frame` (its `level` argument is
    the level's name, the manifest's label; the parameter is RoboBEV's at that level)."""

    spec: nuscenes_c.NuScenesCType
    param: object
    stage = "pixels"

    @property
    def name(self) -> str:
        return self.spec.folder

    def on_image(self, image: np.ndarray, level: str, seed, previous=None) -> np.ndarray:
        out = self.spec.fn(image, self.param, np.random.default_rng(seed), None)
        assert out.shape == image.shape and out.dtype == np.uint8, (self.name, out.shape, out.dtype)
        return out
