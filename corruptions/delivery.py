"""What one exported (type, severity) folder does to a frame's six camera images.

Two kinds of target, both deterministic in (seed, scene, frame, camera):

- `ScheduleTarget`: one of our types (or a family) at our severities 1..5 with our frame and
  camera schedules (`schedule.Schedule`, applied by `faults.apply_to_frame`, both stages, as the
  loader applies them, but on the stored-size images). Folder `<type>/<severity>`.
- `NuScenesCTarget`: one of RoboBEV's 8 types at easy / mid / hard with RoboBEV's parameters and
  camera / frame rules (`nuscenes_c`). Folder `<Type>/<level>`, as nuScenes-C.

`deliver(images, scene, frame, num_frames, previous)` returns (images, corrupted flags, applied)
where `applied[cam]` is (type, severity label) for a corrupted camera and None for a clean one.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from . import nuscenes_c
from .faults import STAGES, Frame, apply_to_frame, record_faults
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

    def describe(self) -> dict:
        d = {"kind": "nuscenes-c", "type": self.folder, "severity": self.level,
             "robobev_severity": self.spec.severities[nuscenes_c.level_index(self.level)],
             "parameter": self.param, "seed": self.seed}
        if self.crashed is not None:
            d["crashed_cameras"] = sorted(self.crashed)
        return d

    def any_corrupted(self, scene: str, frame: int, num_frames: int) -> bool:
        return self.crashed is None or bool(self.crashed)

    def _rng(self, scene: str, frame: int, cam: int) -> np.random.Generator:
        return np.random.default_rng(pixel_seed_of(self.seed, scene, frame, cam))

    def deliver(self, images: list, scene: str, frame: int, num_frames: int, previous: Optional[list]):
        out, flags, applied = [], [], []
        for cam, image in enumerate(images):
            if self.crashed is not None and cam not in self.crashed:
                result = image
            else:
                result = self.spec.fn(image, self.param, self._rng(scene, frame, cam), None)
            changed = result is not image and not np.array_equal(result, image)
            out.append(result if changed else image)
            flags.append(changed)
            applied.append((self.folder, self.level) if changed else None)
        return out, flags, applied
