"""Arithmetic whose result is the same bytes on any x86-64 CPU (issue 32, point 5).

numpy picks its exp / log / sin / cos / arcsin loops at run time (AVX512_SKX, AVX2-FMA3 or baseline,
with different last bits), OpenBLAS picks its matmul kernel per CPU and OpenCV its SIMD paths. So
what turns into a byte is computed here only with + - * / sqrt in float64 on numpy arrays (correctly
rounded, the same on every SIMD width), in a fixed order, from inputs rounded to a grid (`snap`)
far coarser than a last-bit difference and far finer than anything visible; transcendental functions
run once per scalar in Python's `math` (the C library, not numpy's dispatch) or on small tables
that are snapped before use. Pixel maps are handed to OpenCV in its own fixed-point form, and blends
are exact in float32.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

GRID = 2.0 ** -30          # snap grid of geometry (about 1e-9): last-bit noise of 1e-16 almost never crosses it
POS = 2.0 ** -20           # snap grid of world positions (about 1 micrometre): their last-bit noise is about 1e-13 m
WEIGHT_BITS = 12           # blend weights in 1/4096


def snap(x, grid: float = GRID):
    """Round to a multiple of `grid` (a power of two: the result is exact in float64)."""
    return np.rint(np.asarray(x, np.float64) / grid) * grid


def cos_sin(angle: float) -> tuple[float, float]:
    """cos and sin of a scalar through the C library, snapped."""
    return snap_float(math.cos(float(angle))), snap_float(math.sin(float(angle)))


def snap_float(x: float, grid: float = GRID) -> float:
    """`snap` of one Python float (round half to even, as np.rint)."""
    return round(x / grid) * grid


def rotate(r, v: np.ndarray) -> np.ndarray:
    """Vectors (..., 3) times r.T (r: (3, 3)), elementwise in a fixed order (no BLAS); terms whose
    coefficient is exactly zero are left out."""
    cols = [v[..., j] for j in range(3)]
    out = []
    for i in range(3):
        terms = [cols[j] * r[i][j] for j in range(3) if r[i][j] != 0.0]
        acc = terms[0] if terms else np.zeros(v.shape[:-1])
        for term in terms[1:]:
            acc = acc + term
        out.append(acc)
    return np.stack(out, -1)


def remap_maps(m, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cv2.remap's fixed-point maps (CV_16SC2 whole pixels, CV_16UC1 1/32 fractions) of the affine
    image (m[0,0] x + m[0,1] y + m[0,2], m[1,0] x + m[1,1] y + m[1,2]) of float32 planes x, y.
    Elementwise float32 * and + in this order round the same on any SIMD width, and the fixed-point
    maps keep cv2.remap on its integer bilinear path (its float-map path has CPU-specific kernels)."""
    m = np.asarray(m, np.float32)
    u = x * m[0, 0]
    u += y * m[0, 1]
    u += m[0, 2]
    v = x * m[1, 0]
    v += y * m[1, 1]
    v += m[1, 2]
    return cv2.convertMaps(u, v, cv2.CV_16SC2)


def weights(w: np.ndarray) -> np.ndarray:
    """Blend weights in [0, 1] (H, W) -> whole 4096ths, as float32 (H, W, 3)."""
    q = np.rint(np.clip(w, 0.0, 1.0) * (1 << WEIGHT_BITS)).astype(np.float32)
    return np.ascontiguousarray(np.repeat(q[..., None], 3, axis=2))


def blend_base(b: np.ndarray, wa: np.ndarray) -> np.ndarray:
    """The fixed half of `blend`: b * (4096 - wa) + 2048, float32 (whole numbers)."""
    return b.astype(np.float32) * ((1 << WEIGHT_BITS) - wa) + (1 << WEIGHT_BITS - 1)


def blend(a: np.ndarray, wa: np.ndarray, base: np.ndarray) -> np.ndarray:
    """uint8 a * wa / 4096 + the other image's `blend_base`, rounded. Every value is a whole number
    below 2**24 (a * wa < 2**20) or a multiple of 1/4096 below 256, so float32 holds them exactly: no
    rounding happens, and no CPU can round differently."""
    acc = a.astype(np.float32)
    acc *= wa
    acc += base
    acc *= 1.0 / (1 << WEIGHT_BITS)
    return acc.astype(np.uint8)


def gaussian_blur3(img: np.ndarray, sigma: float) -> np.ndarray:
    """3x3 Gaussian blur of a 2-D float array, in float64, edges reflected as OpenCV's BORDER_REFLECT_101."""
    e = math.exp(-0.5 / (sigma * sigma))
    k0, k1 = float(snap(e / (1 + 2 * e))), float(snap(1 / (1 + 2 * e)))
    a = np.pad(np.asarray(img, np.float64), 1, mode="reflect")
    rows = (a[:, :-2] * k0 + a[:, 1:-1] * k1) + a[:, 2:] * k0
    return (rows[:-2] * k0 + rows[1:-1] * k1) + rows[2:] * k0
