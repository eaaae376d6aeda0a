"""Seeded OpenCV corruptions for six-camera streams (numpy + OpenCV only).

Images are uint8 (H, W, 3) arrays in OpenCV's BGR order, in and out. Stable entry points:

- `TYPES`: every type name -> its family (blur, occlusion, exposure, noise, sensor, weather).
- `corrupt(image, name, severity, *, seed=0, previous=None)`: a new corrupted image.
- `REGISTRY` (name -> `CorruptionType`: function, family, parameter per severity), `FAMILIES`,
  `resolve(name_or_family)` -> type names, `SEVERITIES` (1..5).
- `Schedule` / `apply_schedule`: which frames, cameras and severity over a scene (`schedule`).
- `apply_to_frame(frame, schedule, stages)`: the one place a fault is applied to a frame's pixels,
  records (timing) or calibration (`faults`); `register(row)` adds a type at run time (`registry`).
- `contact_sheet(image, ...)`: a types x severities grid (`sheet`).

Parameter tables are for a 704x256 reference image; lengths scale with the image diagonal
(see `base`), so a 1600x900 and a 704x256 view of a scene look equally corrupted.
"""
from .base import REFERENCE_SIZE, SEVERITIES, CorruptionType, length_scale
from .faults import Frame, apply_to_frame
from .registry import FAMILIES, REGISTRY, TYPES, check_severity, corrupt, parameter_rows, register, resolve
from .schedule import NUSCENES_CAMERAS, CameraRule, FrameRule, Schedule, SeverityRule, apply_schedule
from .sheet import contact_sheet

__all__ = [
    "TYPES", "FAMILIES", "REGISTRY", "SEVERITIES", "REFERENCE_SIZE", "CorruptionType", "corrupt",
    "resolve", "check_severity", "parameter_rows", "length_scale", "Schedule", "FrameRule", "CameraRule",
    "SeverityRule", "apply_schedule", "NUSCENES_CAMERAS", "contact_sheet", "Frame", "apply_to_frame", "register",
]
