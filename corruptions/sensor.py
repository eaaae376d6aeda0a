"""Sensor-fault family: camera crash (black), frame lost (black with probability p), stuck camera.

nuScenes-C (RoboBEV) anchors: Camera Crash blacks 2/4/5 of the six cameras in every frame of a
scene, Frame Lost blacks each camera of each frame with p = 1/3, 2/3, 5/6 (our severities 2, 4, 5).
On one image a crash is black at every severity: its nuScenes-C levels are a camera schedule
(`cameras="k:2"`, `"k:4"`, `"k:5"` with `frames="all"`, see `schedule`). Frame lost and stuck carry
their probability p = 1/6 .. 5/6 themselves, one uniform draw per image (so for one seed a frame
lost at severity s is lost at every higher severity); a schedule first picks the eligible frames and
cameras, then p applies.
"""
from __future__ import annotations

import numpy as np

from rctad.errors import UserError

from .base import CorruptionType

FAULT_PROBABILITY = (1 / 6, 1 / 3, 1 / 2, 2 / 3, 5 / 6)


def camera_crash(image: np.ndarray, param, rng: np.random.Generator, previous=None) -> np.ndarray:
    """The camera delivers nothing: an all-black image."""
    return np.zeros_like(image)


def frame_lost(image: np.ndarray, p: float, rng: np.random.Generator, previous=None) -> np.ndarray:
    """With probability p the frame is lost (black); otherwise an unchanged copy."""
    return np.zeros_like(image) if rng.random() < p else image.copy()


def stuck(image: np.ndarray, p: float, rng: np.random.Generator, previous=None) -> np.ndarray:
    """With probability p the camera repeats `previous`, the stream's last delivered frame.

    Without a previous frame (the first frame of a scene, or a single image) there is nothing to
    repeat and the image is returned unchanged (a copy) at every severity. Because `previous` is the
    frame as already delivered, consecutive stuck frames repeat the same old image.
    """
    hit = rng.random() < p
    if previous is None:
        return image.copy()
    if previous.shape != image.shape or previous.dtype != image.dtype:
        raise UserError(f"stuck: previous frame is {previous.dtype} {previous.shape} but the image is "
                        f"{image.dtype} {image.shape}; pass a previous frame of the same size")
    return previous.copy() if hit else image.copy()


SPECS = (
    CorruptionType("camera_crash", "sensor", camera_crash, ("black",) * 5, "(levels = cameras in a schedule)",
                   "camera delivers a black image (nuScenes-C Camera Crash)", random=False),
    CorruptionType("frame_lost", "sensor", frame_lost, FAULT_PROBABILITY, "probability p",
                   "frame black with probability p (nuScenes-C Frame Lost)"),
    CorruptionType("stuck", "sensor", stuck, FAULT_PROBABILITY, "probability p",
                   "previous delivered frame repeated with probability p"),
)
