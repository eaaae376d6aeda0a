"""nuScenes-C's pixel corruptions, written in our own numpy / OpenCV code, at RoboBEV's parameters.

RoboBEV builds nuScenes-C with `corruptions/project/mmdet3d_plugin/corruptions.py` (repository
Daniel-xsy/RoboBEV): Motion Blur, Brightness, Fog and Snow call the `imagecorruptions` package
(bethgelab/imagecorruptions, `imagecorruptions/corruptions.py`) at an integer severity, Color Quant
and Low Light are RoboBEV's own functions there. The functions below compute what those do, with
these deliberate differences (random draws cannot match a global-RNG run anyway):

- every random draw comes from the `numpy.random.Generator` handed in (seeded per image by the
  export), never from the global numpy RNG;
- parameters are absolute pixels at the image's own size (nuScenes-C runs on the stored 1600x900
  JPEGs), so nothing here is scaled by `base.length_scale`;
- the result is truncated to uint8 like RoboBEV's `new_img.astype(np.uint8)`
  (`corruptions/tools/generate_dataset.py`).

Images are uint8 (H, W, 3) in OpenCV BGR order. RoboBEV's loader also hands BGR arrays to these
functions (`img_norm_cfg` has `to_rgb=False`), so where a function treats channel 0 as red (snow's
grey level) we do the same. Each function has the registry's signature `fn(image, param, rng, previous)`.
"""
from __future__ import annotations

import math

import cv2
import numpy as np
from scipy.ndimage import zoom as nd_zoom

_LEVELS = np.arange(256)


def _to_uint8(x: np.ndarray) -> np.ndarray:
    """float values in [0, 255] (clipped first) truncated to uint8, as numpy's astype does."""
    return np.clip(x, 0.0, 255.0).astype(np.uint8)


def posterize(image: np.ndarray, bits: int, rng=None, previous=None) -> np.ndarray:
    """Keep the top `bits` bits of every channel value (PIL.ImageOps.posterize; RoboBEV ColorQuant)."""
    mask = (0xFF << (8 - int(bits))) & 0xFF
    return cv2.LUT(image, (_LEVELS & mask).astype(np.uint8))


def brightness(image: np.ndarray, shift: float, rng=None, previous=None) -> np.ndarray:
    """imagecorruptions' brightness: HSV value V -> min(V + shift, 1) with hue and saturation kept.

    For fixed H and S the RGB values are proportional to V, so the result is x * V' / V per pixel
    (a black pixel, V = 0, becomes the grey V'); computed in float64, then truncated.
    """
    x = image.astype(np.float64) / 255.0                      # (H, W, 3)
    v = x.max(axis=2, keepdims=True)                          # (H, W, 1)
    v_new = np.minimum(v + shift, 1.0)
    ratio = np.divide(v_new, v, out=np.zeros_like(v), where=v > 0)
    out = np.where(v > 0, x * ratio, v_new)
    return _to_uint8(out * 255.0)


def low_light(image: np.ndarray, param: tuple, rng: np.random.Generator, previous=None) -> np.ndarray:
    """RoboBEV LowLight: stretch [min, max] to [0, c] with gamma 2, then Poisson and Gaussian noise.

    `param` = (c, photons, sigma): y = ((x - min) / (max - min))^2 * c on x / 255 (min, max over the
    whole image), then Poisson(y * photons) / photons clipped to [0, 1], then + N(0, sigma) clipped.
    The stored result stays in that dark linear space (RoboBEV does not re-encode it).
    """
    c, photons, sigma = param
    x = image.astype(np.float64) / 255.0
    lo, hi = float(x.min()), float(x.max())
    y = ((x - lo) / (hi - lo)) ** 2 * c if hi > lo else np.zeros_like(x)
    y = np.clip(rng.poisson(y * photons) / photons, 0.0, 1.0)
    return _to_uint8(np.clip(y + rng.normal(0.0, sigma, size=y.shape), 0.0, 1.0) * 255.0)


def motion_kernel(radius: int, sigma: float, angle_deg: float) -> np.ndarray:
    """imagecorruptions' one-sided motion kernel as a 2-D correlation kernel (anchor at the centre).

    Taps i = 0 .. 2r weighted exp(-i^2 / 2 sigma^2) (normalised) sit at the integer offsets
    dy_i = -ceil(i sin(a) - 0.5), dx_i = -ceil(i cos(a) - 0.5); the output pixel is
    sum_i w_i * image[y - dy_i, x - dx_i] with coordinates clamped at the border. (K, K) float32
    """
    width = 2 * int(radius) + 1
    w = np.exp(-np.arange(width, dtype=np.float64) ** 2 / (2.0 * sigma * sigma))
    w /= w.sum()
    s, c = math.sin(math.radians(angle_deg)), math.cos(math.radians(angle_deg))
    dys = [-math.ceil(i * s - 0.5) for i in range(width)]
    dxs = [-math.ceil(i * c - 0.5) for i in range(width)]
    half = max(max(abs(d) for d in dys), max(abs(d) for d in dxs))
    kernel = np.zeros((2 * half + 1, 2 * half + 1), np.float64)
    for wi, dy, dx in zip(w, dys, dxs):
        kernel[half - dy, half - dx] += wi
    return kernel.astype(np.float32)


def _motion(x: np.ndarray, radius: int, sigma: float, angle: float) -> np.ndarray:
    """Float image (H, W[, C]) correlated with `motion_kernel`, replicated border."""
    return cv2.filter2D(x.astype(np.float32), -1, motion_kernel(radius, sigma, angle),
                        borderType=cv2.BORDER_REPLICATE)


def motion_blur(image: np.ndarray, param: tuple, rng: np.random.Generator, previous=None) -> np.ndarray:
    """imagecorruptions' motion blur: `param` = (radius, sigma) px, angle drawn U(-45, 45) degrees."""
    radius, sigma = param
    angle = float(rng.uniform(-45.0, 45.0))
    return _to_uint8(_motion(image, radius, sigma, angle))


def plasma_fractal(size: int, decay: float, rng: np.random.Generator) -> np.ndarray:
    """Diamond-square height map on a size x size torus, normalised to [0, 1]. (size, size) float64

    The construction of imagecorruptions' `plasma_fractal` (start 0 at the corner, the random
    amplitude ("wibble") 100 divided by `decay` each halving; each new point is the mean of its
    four neighbours plus wibble * U(-wibble, wibble)), written in our own code. `size`: a power of 2.
    """
    if size & (size - 1):
        raise ValueError(f"plasma size must be a power of two, got {size}")
    grid = np.zeros((size, size), np.float64)
    step, wibble = size, 100.0

    def noisy_mean(total: np.ndarray) -> np.ndarray:
        return total / 4.0 + wibble * rng.uniform(-wibble, wibble, total.shape)

    while step >= 2:
        half = step // 2
        corners = grid[0::step, 0::step]
        around = corners + np.roll(corners, -1, axis=0)
        around = around + np.roll(around, -1, axis=1)
        grid[half::step, half::step] = noisy_mean(around)             # square centres
        centres, corners = grid[half::step, half::step], grid[0::step, 0::step]
        left = centres + np.roll(centres, 1, axis=0) + corners + np.roll(corners, -1, axis=1)
        grid[0::step, half::step] = noisy_mean(left)                  # diamonds on the corner rows
        top = centres + np.roll(centres, 1, axis=1) + corners + np.roll(corners, -1, axis=0)
        grid[half::step, 0::step] = noisy_mean(top)                   # diamonds on the centre rows
        step, wibble = half, wibble / decay
    grid -= grid.min()
    return grid / grid.max()


def fog(image: np.ndarray, param: tuple, rng: np.random.Generator, previous=None) -> np.ndarray:
    """imagecorruptions' fog: x + c * plasma (one map for all channels), rescaled by max / (max + c).

    `param` = (c, decay); the plasma map is the next power of two >= the longest side, cropped.
    """
    c, decay = param
    h, w = image.shape[:2]
    size = 1 << (max(h, w, 3) - 1).bit_length()
    x = image.astype(np.float64) / 255.0
    peak = float(x.max())
    x += c * plasma_fractal(size, decay, rng)[:h, :w, None]
    return _to_uint8(np.clip(x * peak / (peak + c), 0.0, 1.0) * 255.0)


def _clipped_zoom(layer: np.ndarray, factor: float) -> np.ndarray:
    """The central 1/factor of a 2-D layer, zoomed back up by `factor` (linear), cut to the layer's size."""
    h, w = layer.shape
    ch, cw = int(np.ceil(h / factor)), int(np.ceil(w / factor))
    top, left = (h - ch) // 2, (w - cw) // 2
    return nd_zoom(layer[top:top + ch, left:left + cw], factor, order=1)[:h, :w]


def snow(image: np.ndarray, param: tuple, rng: np.random.Generator, previous=None) -> np.ndarray:
    """imagecorruptions' snow: a zoomed, thresholded, motion-blurred noise layer added twice (once
    rotated by 180 degrees) onto the image brightened towards max(x, 1.5 grey + .5).

    `param` = (mean, sd, zoom, threshold, blur radius, blur sigma, keep): the noise N(mean, sd) per
    pixel; the blur angle is drawn U(-135, -45) degrees; keep weighs the original image.
    """
    mean, sd, factor, threshold, radius, sigma, keep = param
    h, w = image.shape[:2]
    x = image.astype(np.float32) / 255.0
    layer = _clipped_zoom(rng.normal(mean, sd, size=(h, w)), factor)
    layer[layer < threshold] = 0.0
    layer = np.clip(layer, 0.0, 1.0)
    layer = _motion(layer, radius, sigma, float(rng.uniform(-135.0, -45.0)))
    layer = (np.round(layer * 255.0).astype(np.uint8) / 255.0)[..., None]   # (H, W, 1)
    grey = cv2.cvtColor(x, cv2.COLOR_RGB2GRAY)[..., None]                    # channel 0 read as red
    x = keep * x + (1.0 - keep) * np.maximum(x, grey * 1.5 + 0.5)
    return _to_uint8(np.clip(x + layer + np.rot90(layer, k=2), 0.0, 1.0) * 255.0)


def black(image: np.ndarray, param=None, rng=None, previous=None) -> np.ndarray:
    """Camera Crash: an all-black image (RoboBEV sets the crashed views to 0)."""
    return np.zeros_like(image)


def lost(image: np.ndarray, p: float, rng: np.random.Generator, previous=None) -> np.ndarray:
    """Frame Lost: black with probability p (one uniform draw per image), else an unchanged copy."""
    return np.zeros_like(image) if rng.random() < p else image.copy()
