"""Blur family: Gaussian, motion (a centred line at a random angle) and defocus (a disk).

Tables are ImageNet-C's (Hendrycks & Dietterich 2019) pixel values read as lengths on the 704x256
reference image and scaled by `length_scale` (see `base`). Motion blur uses a centred, uniform line
kernel (constant-velocity exposure) so that objects are smeared but not displaced; ImageNet-C's
angle range U(-45, 45) degrees is kept. Large kernels are applied at a reduced working resolution
(`base.at_working_scale`); tests bound the difference to the full-resolution filter.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from .base import CorruptionType, at_working_scale, length_scale

_SUPERSAMPLE = 8  # sub-pixel samples per axis when rasterising kernels


def _subpixel_grid(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Sample offsets of an n x n kernel centred on 0, `_SUPERSAMPLE`^2 samples per pixel. (n*S, n*S) each"""
    s = _SUPERSAMPLE
    axis = (np.arange(n * s, dtype=np.float32) + 0.5) / s - n / 2.0
    return np.meshgrid(axis, axis)


def _pool(samples: np.ndarray, n: int) -> np.ndarray:
    """Average the supersampled coverage back to n x n pixels and normalise to sum 1. (n, n) f32"""
    k = samples.reshape(n, _SUPERSAMPLE, n, _SUPERSAMPLE).mean(axis=(1, 3)).astype(np.float32)
    if k.sum() <= 0:   # a shape below one sub-pixel sample (tiny images): the identity, not 0 / 0
        k[n // 2, n // 2] = 1.0
    return k / k.sum()


def disk_kernel(radius: float, alias_sigma: float = 0.0) -> np.ndarray:
    """Normalised disk of `radius` px (exact area coverage per pixel), softened by `alias_sigma`."""
    n = 2 * math.ceil(radius + 0.5 + 2 * alias_sigma) + 1
    x, y = _subpixel_grid(n)
    k = _pool((x * x + y * y <= radius * radius).astype(np.float32), n)
    if alias_sigma > 0:
        k = cv2.GaussianBlur(k, (0, 0), alias_sigma)
    return k / k.sum()


def line_kernel(length: float, angle_deg: float) -> np.ndarray:
    """Normalised centred segment of `length` px and width 1 at `angle_deg` from the x axis."""
    n = 2 * math.ceil(length / 2 + 1) + 1
    x, y = _subpixel_grid(n)
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    along, across = x * c + y * s, -x * s + y * c
    inside = (np.abs(along) <= max(length, 1.0) / 2) & (np.abs(across) <= 0.5)
    return _pool(inside.astype(np.float32), n)


def gaussian_blur(image: np.ndarray, sigma: float, rng: np.random.Generator, previous=None) -> np.ndarray:
    """Isotropic Gaussian blur, `sigma` reference px."""
    s = sigma * length_scale(image)
    f = max(1, int(s / 1.5))
    # area downscale adds variance f^2/12, linear upscale f^2/6 (full-res px^2): take them off
    s_small = math.sqrt(max(s * s - f * f / 4.0, 0.0625)) / f if f > 1 else s
    return at_working_scale(image, f, lambda im: cv2.GaussianBlur(im, (0, 0), s_small))


def motion_blur(image: np.ndarray, length: float, rng: np.random.Generator, previous=None) -> np.ndarray:
    """Linear motion blur: a centred line of `length` reference px at an angle drawn U(-45, 45) deg."""
    angle = float(rng.uniform(-45.0, 45.0))
    full = length * length_scale(image)
    f = min(2, max(1, int(full / 16)))  # across-motion detail survives only a mild downscale
    kernel = line_kernel(full / f, angle)
    return at_working_scale(image, f, lambda im: cv2.filter2D(im, -1, kernel))


def defocus_blur(image: np.ndarray, param: tuple, rng: np.random.Generator, previous=None) -> np.ndarray:
    """Out-of-focus blur: a disk of radius `param[0]` reference px, edge softened by `param[1]`."""
    radius, alias = param
    scale = length_scale(image)
    r = radius * scale
    f = max(1, int(r / 3))
    kernel = disk_kernel(r / f, alias * scale / f)
    return at_working_scale(image, f, lambda im: cv2.filter2D(im, -1, kernel))


SPECS = (
    CorruptionType("gaussian_blur", "blur", gaussian_blur, (1, 2, 3, 4, 6), "sigma, ref px",
                   "isotropic Gaussian blur (ImageNet-C sigmas)", random=False),
    CorruptionType("motion_blur", "blur", motion_blur, (8, 12, 16, 22, 30), "line length, ref px",
                   "centred linear motion blur at a random angle in [-45, 45] deg"),
    CorruptionType("defocus_blur", "blur", defocus_blur, ((3, .1), (4, .5), (6, .5), (8, .5), (10, .5)),
                   "disk radius/alias sigma, ref px", "disk (out-of-focus) blur (ImageNet-C radii)",
                   random=False),
)
