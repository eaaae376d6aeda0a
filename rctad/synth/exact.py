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

import numpy as np

GRID = 2.0 ** -30          # snap grid of geometry (about 1e-9): last-bit noise of 1e-16 almost never crosses it
TAB_BITS = 5               # cv2.remap's fixed-point fraction: 1/32 pixel (INTER_TAB_SIZE)
WEIGHT_BITS = 12           # blend weights in 1/4096


def snap(x, grid: float = GRID):
    """Round to a multiple of `grid` (a power of two: the result is exact in float64)."""
    return np.rint(np.asarray(x, np.float64) / grid) * grid


def cos_sin(angle: float) -> tuple[float, float]:
    """cos and sin of a scalar through the C library, snapped."""
    return float(snap(math.cos(float(angle)))), float(snap(math.sin(float(angle))))


def affine(m, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(m[0,0] x + m[0,1] y + m[0,2], m[1,0] x + m[1,1] y + m[1,2]), elementwise (no BLAS)."""
    return (x * m[0][0] + y * m[0][1]) + m[0][2], (x * m[1][0] + y * m[1][1]) + m[1][2]


def rotate(r, v: np.ndarray) -> np.ndarray:
    """Vectors (..., 3) times r.T (r: (3, 3)), elementwise in a fixed order (no BLAS)."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([(x * r[i][0] + y * r[i][1]) + z * r[i][2] for i in range(3)], -1)


def remap_maps(u: np.ndarray, v: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Float64 pixel coordinates -> cv2.remap's fixed-point maps (CV_16SC2 integer part, CV_16UC1
    1/32 fraction); points far outside the (w, h) source land two pixels outside it (border)."""
    w, h = size
    n = 1 << TAB_BITS
    fx = np.rint(np.clip(u, -2.0, w + 2.0) * n).astype(np.int32)
    fy = np.rint(np.clip(v, -2.0, h + 2.0) * n).astype(np.int32)
    xy = np.stack([fx >> TAB_BITS, fy >> TAB_BITS], -1).astype(np.int16)
    frac = ((fy & (n - 1)) * n + (fx & (n - 1))).astype(np.uint16)
    return xy, frac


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
