"""Occlusion family: opaque patches, feathered patches, lens dirt (mud splashes), a band across the view.

Strength is the nominal fraction of the image area covered (size-free; overlaps and image borders
make the true fraction somewhat lower). Shape, position, angle and colour come from the generator
and do not depend on the severity; only the sizes grow (by sqrt of the coverage), so for one seed a
higher severity covers a superset of a lower one. Feather widths and the lens-dirt defocus are
reference lengths scaled by `length_scale`.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from .base import CorruptionType, blend, length_scale

_SHIFT = 4  # fillPoly fractional bits: sub-pixel vertices, so sizes grow smoothly
MAX_PATCHES = 3


def _rotated_rect(centre, half_w: float, half_h: float, angle_deg: float) -> np.ndarray:
    """Corner points of a rotated rectangle in fillPoly fixed point. (4, 2) int32"""
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    corners = np.array([[-half_w, -half_h], [half_w, -half_h], [half_w, half_h], [-half_w, half_h]])
    pts = corners @ np.array([[c, s], [-s, c]]) + np.asarray(centre)
    return np.rint(pts * (1 << _SHIFT)).astype(np.int32)


def _patch_layout(image: np.ndarray, rng: np.random.Generator) -> dict:
    """Severity-independent draws for up to MAX_PATCHES patches."""
    h, w = image.shape[:2]
    return {
        "n": int(rng.integers(1, MAX_PATCHES + 1)),
        "centre": rng.uniform([0.1 * w, 0.1 * h], [0.9 * w, 0.9 * h], size=(MAX_PATCHES, 2)),
        "aspect": np.exp(rng.uniform(np.log(0.5), np.log(2.0), size=MAX_PATCHES)),  # width / height
        "angle": rng.uniform(-30.0, 30.0, size=MAX_PATCHES),
        "colour": rng.integers(0, 256, size=(MAX_PATCHES, 3)),
    }


def patch(image: np.ndarray, coverage: float, rng: np.random.Generator, previous=None) -> np.ndarray:
    """1-3 opaque rotated rectangles of random colour covering `coverage` of the area in total."""
    lay = _patch_layout(image, rng)
    area = coverage * image.shape[0] * image.shape[1] / lay["n"]
    out = image.copy()
    for i in range(lay["n"]):
        hw, hh = math.sqrt(area * lay["aspect"][i]) / 2, math.sqrt(area / lay["aspect"][i]) / 2
        pts = _rotated_rect(lay["centre"][i], hw, hh, lay["angle"][i])
        cv2.fillPoly(out, [pts], [int(v) for v in lay["colour"][i]], cv2.LINE_8, _SHIFT)
    return out


def _ellipse_alpha(centre, axes, angle_deg: float, feather: float, box: tuple) -> np.ndarray:
    """Opacity of a soft ellipse inside `box` (y0, y1, x0, x1): 1 for rho < 1 - f, 0 for rho > 1 + f."""
    y0, y1, x0, x1 = box
    yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float32)
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    u, v = (xx - centre[0]) * c + (yy - centre[1]) * s, -(xx - centre[0]) * s + (yy - centre[1]) * c
    rho = np.sqrt((u / axes[0]) ** 2 + (v / axes[1]) ** 2)
    return np.clip((1.0 + feather - rho) / (2.0 * feather), 0.0, 1.0)  # (y1-y0, x1-x0)


def feathered_patch(image: np.ndarray, coverage: float, rng: np.random.Generator, previous=None) -> np.ndarray:
    """1-3 ellipses of random colour with soft edges (opacity ramps over +-35% of the radius)."""
    lay = _patch_layout(image, rng)
    h, w = image.shape[:2]
    area = coverage * h * w / lay["n"]
    out = image.copy()
    feather = 0.35
    for i in range(lay["n"]):
        a = math.sqrt(area * lay["aspect"][i] / math.pi)  # semi-axes with pi a b = area
        b = math.sqrt(area / lay["aspect"][i] / math.pi)
        reach = (1 + feather) * max(a, b)
        cx, cy = lay["centre"][i]
        box = (max(0, int(cy - reach)), min(h, int(cy + reach) + 1), max(0, int(cx - reach)), min(w, int(cx + reach) + 1))
        if box[0] >= box[1] or box[2] >= box[3]:
            continue
        alpha = _ellipse_alpha((cx, cy), (a, b), lay["angle"][i], feather, box)
        region = out[box[0]:box[1], box[2]:box[3]]
        out[box[0]:box[1], box[2]:box[3]] = blend(region, tuple(int(v) for v in lay["colour"][i]), alpha)
    return out


def lens_dirt(image: np.ndarray, coverage: float, rng: np.random.Generator, previous=None) -> np.ndarray:
    """Mud splashes on the lens: 2-5 blobs with satellite droplets, brown, out of focus.

    Drawn on a grid of about the reference resolution, defocused by 1.5 reference px, upscaled.
    """
    h, w = image.shape[:2]
    f = max(1.0, length_scale(image))
    gh, gw = max(1, round(h / f)), max(1, round(w / f))
    n = int(rng.integers(2, 6))
    centres = rng.uniform([0, 0], [gw, gh], size=(5, 2))
    drops = 8
    drop_angle = rng.uniform(0, 2 * np.pi, size=(5, drops))
    drop_dist = rng.uniform(1.1, 2.2, size=(5, drops))
    drop_size = rng.uniform(0.12, 0.35, size=(5, drops))
    blob_axes = rng.uniform(0.7, 1.3, size=(5, 2))
    blob_angle = rng.uniform(0, 180, size=5)
    mud = np.array([35.0, 60.0, 95.0]) * rng.uniform(0.7, 1.2)  # BGR brown, lighter or darker
    # main blob (pi R^2) plus droplets (~ sum r^2 = 8 * 0.06 R^2): nominal area per splash ~ 1.5 pi R^2
    radius = math.sqrt(coverage * gh * gw / (n * math.pi * 1.5))
    mask = np.zeros((gh, gw), np.float32)
    for i in range(n):
        cx, cy = centres[i]
        axes = (max(1, round(radius * blob_axes[i, 0])), max(1, round(radius * blob_axes[i, 1])))
        cv2.ellipse(mask, (round(cx), round(cy)), axes, blob_angle[i], 0, 360, 1.0, -1, cv2.LINE_AA)
        for j in range(drops):
            d, a = drop_dist[i, j] * radius, drop_angle[i, j]
            cv2.circle(mask, (round(cx + d * math.cos(a)), round(cy + d * math.sin(a))),
                       max(1, round(drop_size[i, j] * radius)), 1.0, -1, cv2.LINE_AA)
    mask = cv2.GaussianBlur(mask, (0, 0), 1.5)
    alpha = cv2.resize(mask, (w, h), interpolation=cv2.INTER_LINEAR) * 0.95
    return blend(image, tuple(int(v) for v in np.clip(mud, 0, 255)), np.clip(alpha, 0.0, 1.0))


def band(image: np.ndarray, width: float, rng: np.random.Generator, previous=None) -> np.ndarray:
    """An opaque dark straight band (a cable, wiper, strap) `width` x diagonal wide, any angle."""
    h, w = image.shape[:2]
    centre = rng.uniform([0.2 * w, 0.2 * h], [0.8 * w, 0.8 * h])
    angle = float(rng.uniform(0.0, 180.0))
    colour = [int(v) for v in rng.integers(0, 60, size=3)]
    diag = math.hypot(w, h)
    out = image.copy()
    cv2.fillPoly(out, [_rotated_rect(centre, diag, width * diag / 2, angle)], colour, cv2.LINE_8, _SHIFT)
    return out


SPECS = (
    CorruptionType("patch", "occlusion", patch, (.04, .08, .14, .22, .32), "area fraction",
                   "1-3 opaque rectangles of random colour"),
    CorruptionType("feathered_patch", "occlusion", feathered_patch, (.04, .08, .14, .22, .32),
                   "area fraction", "1-3 soft-edged ellipses of random colour"),
    CorruptionType("lens_dirt", "occlusion", lens_dirt, (.03, .06, .10, .15, .22), "area fraction",
                   "out-of-focus mud splashes with droplets"),
    CorruptionType("band", "occlusion", band, (.03, .06, .10, .15, .22), "width / diagonal",
                   "opaque dark band across the view at a random angle"),
)
