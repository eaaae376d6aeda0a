"""Alignment faults: a camera that lags (`lag`) and a calibration that is off (`extrinsic`).

Both are 3D_Corruptions_AD's "Alignment" corruptions (thu-ml/3D_Corruptions_AD, `LiDAR_corruptions.py`
`temporal_alignment_noise` / `spatial_alignment_noise` and their use in its mmdet3d pipelines; facts
read, code not copied):

- Temporal misalignment: severity 1..5 is a lag of 2 / 4 / 6 / 8 / 10 frames; the camera images of
  the sample are replaced by the camera sweep that many frames earlier (nuScenes cameras run at
  12 Hz: 0.17 .. 0.83 s). Where fewer earlier sweeps exist, the oldest one is used, and with none
  the image stays.
- Spatial misalignment: Gaussian noise, drawn per sample, added to the lidar-to-camera extrinsic:
  to each of the 9 entries of the rotation block with sigma cr = 2 x (.002 .004 .006 .008 .010) and to
  each translation axis with sigma ct = 2 x (.02 .04 .06 .08 .10) m. The images stay true.

Ours, per camera and in schedules like every type (the schedule picks the frames and cameras):

- `lag` at severity k (1..5): camera c at key frame i delivers the true image (the file as captured)
  of key frame max(0, i - k) of its scene. We read key frames only (2 Hz: 0.5 .. 2.5 s; the embedded
  set has no camera sweeps), so k counts key frames, not 12 Hz sweeps. Scene start: with fewer than
  k earlier key frames the camera delivers the scene's first frame (the reference's clamp to the
  oldest available frame); at frame 0 it delivers its own image, which is not a fault (flag 0).
- `extrinsic` at severity s: the camera-to-ego transform handed to the model becomes
  cam_to_ego @ D, D a rigid motion in the camera's own axes: rotation by the rotation vector
  w ~ N(0, sr^2 I) and shift t ~ N(0, ct^2 I) m. ct is the reference's; sr = cr / sqrt(2) rad is the
  rotational (skew-symmetric) part of its iid matrix noise of sigma cr (the symmetric rest is a
  scale / shear that a rigid calibration, a quaternion in calibrated_sensor, cannot hold):
  0.162 / 0.324 / 0.486 / 0.648 / 0.810 deg and 0.04 / 0.08 / 0.12 / 0.16 / 0.20 m per axis at 1..5.
  One draw per (seed, scene, frame, camera) (the schedule's pixel seed), the same six normals at
  every severity, so a higher severity perturbs along the same direction, further.

Neither changes pixels: they act on which file a camera delivers and on the calibration. Each row
says so (`acts_on` "timing" / "calibration") and carries its record stage (`lag_records`,
`extrinsic_records`: the camera's source frame, its calibration offset), which `faults.apply_to_frame`
runs on the frame records; the stream (`rctad.data.record_faults`) and the export's links and tables
(`rctad.corruptions.export`) read what it hands back, and `apply_schedule` (pixels) leaves those
cameras alone.
`corrupt(image, "lag" | "extrinsic", s)` serves single images and the contact sheet: lag shows
`previous` (standing for the frame k ago) or the image itself; extrinsic shows the image as the
perturbed rotation makes the model see it (a homography with a nominal nuScenes-like focal length,
shift left out because its effect depends on depth), an illustration only.
"""
from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from rctad.errors import UserError

from .base import CorruptionType

LAG_FRAMES = (1, 2, 3, 4, 5)                                    # key frames of delay at severity 1..5
REFERENCE_CR = tuple(2 * c for c in (0.002, 0.004, 0.006, 0.008, 0.010))   # 3D_Corruptions_AD rotation-entry sigma
REFERENCE_CT = tuple(2 * c for c in (0.02, 0.04, 0.06, 0.08, 0.10))        # 3D_Corruptions_AD shift sigma (m)
ROTATION_SIGMA_DEG = tuple(math.degrees(c / math.sqrt(2.0)) for c in REFERENCE_CR)
SHIFT_SIGMA_M = REFERENCE_CT
EXTRINSIC_PARAMS = tuple(zip(ROTATION_SIGMA_DEG, SHIFT_SIGMA_M))  # (rotation sigma deg, shift sigma m) per axis
NOMINAL_FOCAL = 0.79  # focal length / image width of nuScenes' front camera (1266 px at 1600 px), for the view only
SINGLE_IMAGE_NOTE = {   # printed by `rctad corrupt IMAGE --type lag|extrinsic`
    "lag": "lag on one image: the output is --previous (standing for the frame k key frames ago), or the image "
           "itself without one; in a stream use `rctad eval --corrupt lag` or `rctad corrupt export --type lag`",
    "extrinsic": "extrinsic on one image: an illustration of the perturbed rotation (nominal intrinsics); the fault "
                 "itself leaves the images true and changes the calibration (`rctad eval --corrupt extrinsic`)",
}


def lag_source(frame: int, k: int) -> int:
    """The key frame a camera lagging by k delivers at `frame` (clamped to the scene's first frame)."""
    return max(0, int(frame) - int(k))


def rotation_from_vector(w: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation vector w (3,) (axis * angle, rad) -> (3, 3) rotation matrix."""
    w = np.asarray(w, dtype=np.float64)
    angle = float(np.linalg.norm(w))
    if angle == 0.0:
        return np.eye(3)
    k = w / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * kx + (1.0 - math.cos(angle)) * (kx @ kx)


def extrinsic_normals(seed) -> np.ndarray:
    """The six standard normals of one draw (rotation vector, shift), the same at every severity. (6,)"""
    return np.random.default_rng(seed).standard_normal(6)


def extrinsic_delta(severity: int, seed) -> np.ndarray:
    """D (4, 4): rotation by w = sr * z[:3] rad, shift t = ct * z[3:] m, z = `extrinsic_normals(seed)`."""
    return _delta(EXTRINSIC_PARAMS[int(severity) - 1], seed)


def _delta(param, seed) -> np.ndarray:
    """`extrinsic_delta` at the parameter (rotation sigma deg, shift sigma m) of a severity. (4, 4)"""
    sigma_deg, sigma_m = param
    z = extrinsic_normals(seed)
    d = np.eye(4)
    d[:3, :3] = rotation_from_vector(np.radians(sigma_deg) * z[:3])
    d[:3, 3] = sigma_m * z[3:]
    return d


# --- the record stage (faults.apply_to_frame) ----------------------------------------------------

def lag_records(camera, k: int, seed=None):
    """The camera delivering the capture of key frame max(0, frame - k) (its scene's first at the start)."""
    return dataclasses.replace(camera, source=lag_source(camera.frame, k))


def extrinsic_records(camera, param, seed):
    """The camera's calibration offset by D, one draw per (seed, scene, frame, camera) (`extrinsic_delta`)."""
    return dataclasses.replace(camera, delta=_delta(param, seed))


# --- single-image views (registry functions) -----------------------------------------------------

def lag_view(image: np.ndarray, k: int, rng: np.random.Generator, previous=None) -> np.ndarray:
    """`previous` stands for the frame k key frames ago: delivered as it is; without it the image."""
    if previous is None:
        return image.copy()
    if previous.shape != image.shape or previous.dtype != image.dtype:
        raise UserError(f"lag: previous frame is {previous.dtype} {previous.shape} but the image is "
                        f"{image.dtype} {image.shape}; pass a previous frame of the same size")
    return previous.copy()


def extrinsic_view(image: np.ndarray, param, rng: np.random.Generator, previous=None) -> np.ndarray:
    """The image moved as the perturbed rotation makes the model see it: H = K R^T K^-1 (nominal K)."""
    sigma_deg, _ = param
    h, w = image.shape[:2]
    z = rng.standard_normal(6)
    rot = rotation_from_vector(np.radians(sigma_deg) * z[:3])
    k = np.array([[NOMINAL_FOCAL * w, 0.0, w / 2.0], [0.0, NOMINAL_FOCAL * w, h / 2.0], [0.0, 0.0, 1.0]])
    hom = k @ rot.T @ np.linalg.inv(k)
    return cv2.warpPerspective(image, hom, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


SPECS = (
    CorruptionType("lag", "alignment", lag_view, LAG_FRAMES, "key frames k (delivers frame i - k)",
                   "camera delivers the image of k key frames ago (3D_Corruptions_AD temporal misalignment)", random=False,
                   acts_on="timing", on_records=lag_records, note=SINGLE_IMAGE_NOTE["lag"]),
    CorruptionType("extrinsic", "alignment", extrinsic_view, EXTRINSIC_PARAMS, "sigma rotation deg / shift m per axis",
                   "calibration given to the model rotated / shifted, images true (3D_Corruptions_AD spatial misalignment)",
                   acts_on="calibration", on_records=extrinsic_records, note=SINGLE_IMAGE_NOTE["extrinsic"]),
)
RECORD_TYPES = tuple(spec.name for spec in SPECS if spec.stage == "records")   # ("lag", "extrinsic")
