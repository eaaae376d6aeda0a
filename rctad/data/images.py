"""Camera images for the network: JPEG decode (at reduced size when it pays), resize, crop, normalise.

The preset's input (H, W) is reached as the devkit-based BEV detectors do: scale the stored image to
width W (aspect kept), then keep the bottom H rows (the sky is cut; zero rows are added on top when
the scaled image is shorter). Decoding uses libjpeg's DCT scaling (`cv2.IMREAD_REDUCED_COLOR_{2,4,8}`)
when the reduced image is still at least the scaled size, which is several times faster at 1600x900.
`ImageTransform.intrinsics` applies the same pixel mapping to the camera matrix, with pixel centres at
integer coordinates: u' = (u + 0.5) * s - 0.5 per step, so projections land on the same pixels.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from rctad.data.jpeg_markers import marker_problem
from rctad.errors import UserError

IMAGENET_MEAN_RGB = np.array([0.485, 0.456, 0.406], dtype=np.float32) * 255
IMAGENET_STD_RGB = np.array([0.229, 0.224, 0.225], dtype=np.float32) * 255
_REDUCED = {1: cv2.IMREAD_COLOR, 2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4,
            8: cv2.IMREAD_REDUCED_COLOR_8}


@dataclass(frozen=True)
class ImageTransform:
    """How a stored (H0, W0) image becomes the network's (H, W) input."""

    src_hw: tuple[int, int]   # stored JPEG size
    dst_hw: tuple[int, int]   # network input size

    @property
    def reduction(self) -> int:
        """Largest libjpeg reduction whose output is still at least the scaled size."""
        sh, sw = self.scaled_hw
        return max((f for f in _REDUCED if -(-self.src_hw[0] // f) >= sh and -(-self.src_hw[1] // f) >= sw), default=1)

    @property
    def scaled_hw(self) -> tuple[int, int]:
        """Size after resizing to the target width, aspect kept (before the crop)."""
        h0, w0 = self.src_hw
        w = self.dst_hw[1]
        return max(1, int(round(h0 * w / w0))), w

    @property
    def top(self) -> int:
        """Rows removed at the top (negative: rows of zeros added)."""
        return self.scaled_hw[0] - self.dst_hw[0]

    @property
    def decoded_hw(self) -> tuple[int, int]:
        """Size libjpeg returns at `reduction` (it rounds up)."""
        f = self.reduction
        return -(-self.src_hw[0] // f), -(-self.src_hw[1] // f)

    def scale(self) -> tuple[float, float]:
        """Total x, y scale from stored to scaled pixels: decode by 1/f, then resize to `scaled_hw`."""
        f, (dh, dw), (sh, sw) = self.reduction, self.decoded_hw, self.scaled_hw
        return sw / (f * dw), sh / (f * dh)

    def intrinsics(self, k: np.ndarray) -> np.ndarray:
        """(..., 3, 3) camera matrices at the stored size -> at the network input.

        Pixel centres at integers: u' = (u + 0.5) * sx - 0.5 (decode and resize), v' = (v + 0.5) * sy - 0.5 - top.
        """
        sx, sy = self.scale()
        out = np.array(k, dtype=np.float64, copy=True)
        out[..., 0, :] *= sx
        out[..., 1, :] *= sy
        out[..., 0, 2] += 0.5 * sx - 0.5
        out[..., 1, 2] += 0.5 * sy - 0.5 - self.top
        return out

    def apply(self, decoded: np.ndarray) -> np.ndarray:
        """Decoded (h, w, 3) uint8 (already reduced) -> (H, W, 3) uint8."""
        sh, sw = self.scaled_hw
        if decoded.shape[:2] != (sh, sw):
            # after the libjpeg reduction the remaining factor is > 1/2, where bilinear does not alias
            # and is ~10x faster than INTER_AREA; both map pixel centres as u' = (u + 0.5) * s - 0.5
            mild = sw * 2 >= decoded.shape[1]
            decoded = cv2.resize(decoded, (sw, sh), interpolation=cv2.INTER_LINEAR if mild else cv2.INTER_AREA)
        top = self.top
        if top >= 0:
            return decoded[top:top + self.dst_hw[0]]
        pad = np.zeros((-top, sw, 3), dtype=np.uint8)
        return np.concatenate([pad, decoded], axis=0)


def read_jpeg(path: str | Path, reduction: int = 1) -> np.ndarray:
    """(h, w, 3) uint8 BGR; a missing, truncated, structurally damaged (`jpeg_markers`) or undecodable
    file raises UserError."""
    path = Path(path)
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError:
        raise UserError(f"camera image '{path}' is missing or unreadable; restore the dataset's samples/ folder") from None
    if data.size < 4 or data[0] != 0xFF or data[1] != 0xD8:
        raise UserError(f"camera image '{path}' is not a JPEG; re-extract or rewrite the dataset")
    tail = np.flatnonzero(data[-64:] != 0)  # a JPEG ends with the EOI marker FF D9 (padding aside)
    end = data.size - 64 + tail[-1] if tail.size else -1
    if end < 1 or data[end - 1] != 0xFF or data[end] != 0xD9:
        raise UserError(f"camera image '{path}' is truncated (no JPEG end marker); re-extract or rewrite the dataset")
    problem = marker_problem(data)
    if problem is not None:
        raise UserError(f"camera image '{path}' is corrupt ({problem}); re-extract or rewrite the dataset")
    return decode_jpeg(data, reduction, path)


def decode_jpeg(data: np.ndarray, reduction: int = 1, what: str | Path = "JPEG bytes") -> np.ndarray:
    """Encoded JPEG bytes (uint8 array) -> (h, w, 3) uint8 BGR, libjpeg-reduced by `reduction`."""
    img = cv2.imdecode(data, _REDUCED[reduction])
    if img is None:
        raise UserError(f"camera image '{what}' is corrupt (OpenCV cannot decode it); re-extract or rewrite the dataset")
    return img


def normalise(images_bgr: list[np.ndarray]) -> np.ndarray:
    """Six (H, W, 3) uint8 BGR -> (6, 3, H, W) float32 RGB, ImageNet mean/std normalised.

    Channel by channel into one preallocated array (about 10x faster than a stacked float pipeline).
    """
    h, w, _ = images_bgr[0].shape
    out = np.empty((len(images_bgr), 3, h, w), dtype=np.float32)   # (6, 3, H, W)
    for i, img in enumerate(images_bgr):
        bgr = cv2.split(img)
        for c in range(3):  # RGB channel c is BGR channel 2 - c
            plane = out[i, c]
            plane[...] = bgr[2 - c]
            plane -= IMAGENET_MEAN_RGB[c]
            plane *= 1.0 / IMAGENET_STD_RGB[c]
    return out
