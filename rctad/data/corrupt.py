"""The corruption hook of the frame stream: the one place a corruption touches the images.

A hook is `corrupt(images_bgr, record, frame_index, previous) -> (images, corrupted)`: six (H, W, 3)
uint8 BGR images at the network size (after resize + crop, before normalisation), the frame's
record, its index in its scene, and the images this stream delivered for the previous frame of the
same scene (None at a scene start, on a resumed epoch's first step and after padding); it returns six
images of the same shape and six flags saying which cameras it changed. Hooks must be picklable
(DataLoader workers) and deterministic given their arguments.

A schedule's faults reach a stream through `schedule_stream(schedule, records)`: its record faults
(timing, calibration) change the records before any image is read (`record_faults.py`), and its
pixel faults run in the hook (`ScheduleCorruption`); both are stages of
`rctad.corruptions.faults.apply_to_frame`, so no fault is named in the data layer.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Callable, Optional

import numpy as np

from rctad.data.records import SampleRecord
from rctad.errors import UserError

if TYPE_CHECKING:
    from rctad.corruptions.schedule import Schedule

CorruptFn = Callable[[list, SampleRecord, int, Optional[list]], tuple[list, list]]


def schedule_stream(schedule: Schedule, records: list[SampleRecord]) -> tuple[list[SampleRecord], "ScheduleCorruption"]:
    """(the records with the schedule's record faults applied, the hook applying its pixel faults)."""
    from rctad.data.record_faults import apply_record_faults
    records, record_flags = apply_record_faults(schedule, records)
    return records, ScheduleCorruption(schedule, records, record_flags)


class ScheduleCorruption:
    """Adapter from `rctad.corruptions.schedule.apply_schedule` (the pixel stage) to the hook signature."""

    def __init__(self, schedule: Schedule, records: list[SampleRecord], record_flags: dict | None = None):
        self.schedule = schedule
        self.record_flags = record_flags or {}   # token -> per-camera flags of its record faults (record_faults.py)
        self.num_frames: dict[str, int] = {}  # frames per scene (its last index + 1)
        for r in records:
            self.num_frames[r.scene_name] = max(self.num_frames.get(r.scene_name, 0), r.index_in_scene + 1)

    def __call__(self, images, record: SampleRecord, frame_index: int, previous):
        from rctad.corruptions.schedule import apply_schedule
        out, flags = apply_schedule(images, self.schedule, record.scene_name, frame_index,
                                    self.num_frames[record.scene_name], previous)
        extra = self.record_flags.get(record.token)
        return out, flags if extra is None else [a or b for a, b in zip(flags, extra)]


def apply_hook(hook: CorruptFn | None, images: list[np.ndarray], record: SampleRecord, previous):
    """Run a hook (or none) and check what it hands back."""
    if hook is None:
        return images, [False] * len(images)
    out, flags = hook(images, record, record.index_in_scene, previous)
    out, flags = list(out), [bool(f) for f in flags]
    if len(out) != len(images) or len(flags) != len(images):
        raise UserError(f"corruption hook returned {len(out)} images / {len(flags)} flags, expected {len(images)}")
    for a, b in zip(out, images):
        if a.shape != b.shape or a.dtype != np.uint8:
            raise UserError(f"corruption hook returned an image of {a.shape} {a.dtype}; expected {b.shape} uint8")
    return out, flags
