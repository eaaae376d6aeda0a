"""The one place a fault is applied to a frame: its pixels, its records (timing) or its calibration.

A `Frame` is one key frame of one scene as its cameras deliver it: per camera (`Camera`) the image
and the image delivered at the previous frame (where pixels are at hand), the key frame whose
capture it delivers (`source`; a timing fault moves it) and the offset of its calibration
(`delta`, cam_to_ego' = cam_to_ego @ delta; a calibration fault sets it). A schedule says what
hits each camera (`Schedule.hit`: the fault, its level, checked where the schedule was parsed,
and its seed), and `apply_to_frame(frame, schedule, stages)` hands every hit camera to its fault's
stage, declared by the fault (`CorruptionType.stage`):

- "records": `on_records(camera, parameter, seed) -> camera` (timing, calibration). It needs no
  pixels, so it runs on the frame records before any image is read: the eval stream turns the
  result into each record's camera paths and cam_to_ego (`rctad.data.record_faults`), the export
  into links to the source frame's file and nuScenes calibration tables (`export`, `export_tables`);
- "pixels": `fn(image, parameter, rng, previous)` on the images at hand (network size in the
  stream, stored size in the export, rendered in closed loop), rng = default_rng(the seed).

A camera is flagged (`Frame.applied`: the fault's name and level) where its fault changed it: other
pixels, another source frame, or a calibration offset. So a new fault is one registry row (pixels),
or its module with its `on_records` plus one registry row (records); nothing here or in the stream,
the export or the data layer names a fault.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Optional, Protocol, Sequence

import numpy as np

from .base import check_image

STAGES = ("records", "pixels")   # the order a frame is faulted in where both run on it (the export)


@dataclass(frozen=True)
class Camera:
    """One camera of a frame as a fault sees it and hands it on."""

    index: int                               # camera index (CAMERAS order)
    frame: int                               # the key frame's index in its scene
    source: int                              # the key frame whose capture it delivers (timing faults move it)
    delta: Optional[np.ndarray] = None       # (4, 4) calibration offset, cam_to_ego @ delta (None: true)
    image: Optional[np.ndarray] = None       # (H, W, 3) uint8 BGR, where pixels are at hand
    previous: Optional[np.ndarray] = None    # its image delivered at the previous frame (None at a scene start)


@dataclass(frozen=True)
class Frame:
    """One key frame of a scene: its cameras and, per camera, the (name, level) of the fault that changed it."""

    scene: str
    index: int
    num_frames: int
    cameras: tuple
    applied: tuple

    @classmethod
    def of(cls, scene: str, index: int, num_frames: int, num_cameras: int, images: Optional[Sequence] = None,
           previous: Optional[Sequence] = None) -> "Frame":
        """A clean frame; `images` (uint8 BGR, one per camera, checked) and `previous` where pixels are at hand."""
        if images is not None and len(images) != num_cameras:
            raise ValueError(f"expected {num_cameras} camera images, got {len(images)}")
        if previous is not None and len(previous) != num_cameras:
            raise ValueError(f"previous has {len(previous)} images, expected {num_cameras}")
        for image in images or ():
            check_image(image)
        cameras = tuple(Camera(c, index, index, None, None if images is None else images[c],
                               None if previous is None else previous[c]) for c in range(num_cameras))
        return cls(scene, index, num_frames, cameras, (None,) * num_cameras)

    @property
    def images(self) -> list:
        return [c.image for c in self.cameras]

    @property
    def corrupted(self) -> list[bool]:
        return [a is not None for a in self.applied]


class Fault(Protocol):
    """What `apply_to_frame` asks of a fault: a registry row (`base.CorruptionType`), or an export
    target's own (`delivery.NuScenesCFault`)."""

    name: str
    stage: str   # "pixels" | "records"

    def on_image(self, image: np.ndarray, level, seed, previous: Optional[np.ndarray]) -> np.ndarray:
        """pixels: the new image (or the same object where nothing changes)."""

    def on_camera(self, camera: Camera, level, seed) -> Camera:
        """records: the camera with its source frame (timing) or calibration offset moved."""


@dataclass(frozen=True)
class Hit:
    """What a schedule puts on one camera of one frame: a fault at a level (1..5, already checked) with its seed."""

    fault: Fault
    level: int
    seed: np.random.SeedSequence


@dataclass(frozen=True)
class CameraFault:
    """What a record fault did to one camera of one frame (`record_faults`)."""

    type: str
    severity: int
    source_frame: Optional[int] = None     # timing: the key frame whose capture is delivered
    delta: Optional[np.ndarray] = None     # calibration: (4, 4) D, cam_to_ego' = cam_to_ego @ D


def perturb_cam_to_ego(cam_to_ego: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """cam_to_ego @ D: the camera believed moved by a calibration offset D in its own axes. (4, 4) float64"""
    return np.asarray(cam_to_ego, dtype=np.float64) @ delta


def _apply(hit: Hit, cam: Camera) -> tuple[Camera, bool]:
    """(the camera after the hit's fault, whether the fault changed it)."""
    fault = hit.fault
    if fault.stage == "records":
        out = fault.on_camera(cam, hit.level, hit.seed)
        return out, out.source != cam.source or out.delta is not None
    image = fault.on_image(cam.image, hit.level, hit.seed, cam.previous)
    if image is cam.image or np.array_equal(image, cam.image):
        return cam, False              # left as it was: handed on as it came (the same image object)
    return dataclasses.replace(cam, image=image), True


def apply_to_frame(frame: Frame, schedule, stages: Sequence[str] = STAGES) -> Frame:
    """The frame with every fault the schedule puts on it whose stage is in `stages` (module docstring).

    `schedule` answers `hit(scene, frame, camera, num_frames) -> Hit | None` (a `Schedule`, or an
    export target with rules of its own: `delivery.NuScenesCTarget`). A camera the schedule leaves
    clean, hits with a fault of another stage, or whose fault leaves it as it was, is handed on as it
    came (its image the same object)."""
    cameras, applied = list(frame.cameras), list(frame.applied)
    for cam in range(len(cameras)):
        hit = schedule.hit(frame.scene, frame.index, cam, frame.num_frames)
        if hit is None or hit.fault.stage not in stages:
            continue
        cameras[cam], changed = _apply(hit, cameras[cam])
        if changed:
            applied[cam] = (hit.fault.name, hit.level)
    return dataclasses.replace(frame, cameras=tuple(cameras), applied=tuple(applied))


def record_faults(schedule, scene: str, frame: int, num_frames: int) -> list[Optional[CameraFault]]:
    """Per camera (CAMERAS order): what the schedule's record faults do there, or None.

    None also where the schedule picks a pixel type, leaves the camera clean, or picks a fault that
    changes nothing there (`lag` at a scene's first frame: nothing earlier to deliver)."""
    done = apply_to_frame(Frame.of(scene, frame, num_frames, len(schedule.camera_names)), schedule, ("records",))
    return [None if a is None else CameraFault(a[0], a[1], None if c.source == frame else c.source, c.delta)
            for c, a in zip(done.cameras, done.applied)]
