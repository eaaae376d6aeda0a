"""Weather-like types as nuScenes-C has them: colour quantisation, fog, snow.

- color_quant: nuScenes-C posterises to 4/3/2 bits (16/8/4 levels, our severities 2/4/5); we
  quantise each channel to 32, 16, 11, 8, 4 evenly spaced levels, rounding to the nearest level.
- fog: a haze of airlight A blended in with opacity F = 1 - exp(-beta * d), the density d a
  fractal (octave-summed value noise) field, twice as dense at the top of the view (far) as at
  the bottom (near); the mean opacity is about .3 .4 .5 .6 .7 for severities 1..5.
- snow: the scene whitened by a flat snow haze, then falling flakes (two sizes, short streaks at a
  common slant). Flake counts are per view (not per pixel), flake sizes and the noise-cell sizes
  of the fog are reference lengths, so the look does not depend on the resolution.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from .base import CorruptionType, blend, length_scale
from .blur import line_kernel

_LEVELS = np.arange(256, dtype=np.float32)
AIRLIGHT = (214, 208, 200)  # BGR, a light blue-grey
SNOW_WHITE = (250, 248, 245)
SNOW_MAX_FLAKES = 3000  # draws do not depend on severity: severity s uses the first count(s) flakes
_SHIFT = 4  # fractional bits of flake centres and radii


def color_quant(image: np.ndarray, levels: int, rng: np.random.Generator, previous=None) -> np.ndarray:
    """Each channel rounded to the nearest of `levels` evenly spaced values in 0..255."""
    step = 255.0 / (levels - 1)
    table = np.clip(np.rint(np.rint(_LEVELS / step) * step), 0, 255).astype(np.uint8)
    return cv2.LUT(image, table)


def fractal_field(shape: tuple, cell: float, rng: np.random.Generator, octaves: int = 5) -> np.ndarray:
    """Zero-mean, unit-variance smooth noise: value-noise octaves of cell size cell, cell/2, ...

    Built coarse to fine (each octave upsampled x2, then the next octave's noise added with half
    the amplitude), one final resize to `shape` (H, W). (H, W) float32
    """
    h, w = shape
    gh, gw = max(2, math.ceil(h / cell) + 1), max(2, math.ceil(w / cell) + 1)
    field = rng.standard_normal((gh, gw)).astype(np.float32)
    amp = 1.0
    for _ in range(octaves - 1):
        gh, gw, amp = gh * 2, gw * 2, amp * 0.5
        field = cv2.resize(field, (gw, gh), interpolation=cv2.INTER_LINEAR)
        field += amp * rng.standard_normal((gh, gw)).astype(np.float32)
    field = cv2.resize(field, (w, h), interpolation=cv2.INTER_LINEAR)
    return (field - field.mean()) / max(float(field.std()), 1e-6)


def fog(image: np.ndarray, beta: float, rng: np.random.Generator, previous=None) -> np.ndarray:
    """Haze: image * (1 - F) + AIRLIGHT * F with F = 1 - exp(-beta * d), d a fractal density ~ 1."""
    h, w = image.shape[:2]
    f = max(1.0, length_scale(image))  # the opacity is smooth: compute it near the reference size
    gh, gw = max(2, round(h / f)), max(2, round(w / f))
    density = np.clip(1.0 + 0.25 * fractal_field((gh, gw), 220.0 * length_scale(image) / f, rng), 0.2, 2.0)
    density *= np.linspace(1.3, 0.65, gh, dtype=np.float32)[:, None]  # far (top) denser than near (bottom)
    opacity = (1.0 - np.exp(-beta * density)).astype(np.float32)  # (gh, gw)
    return blend(image, AIRLIGHT, cv2.resize(opacity, (w, h), interpolation=cv2.INTER_LINEAR))


def snow(image: np.ndarray, param: tuple, rng: np.random.Generator, previous=None) -> np.ndarray:
    """Snow: haze towards white (`param[2]`), then `param[0]` flakes per view of radius `param[1]` ref px.

    A quarter of the flakes are near ones at twice the radius; all fall along one slant
    (U(-20, 20) deg from vertical), streaked over 4 radii. Drawn on a grid of about the reference
    size, then upscaled.
    """
    count, radius, haze = param
    h, w = image.shape[:2]
    f = max(1.0, length_scale(image))
    grid = (max(1, round(h / f)), max(1, round(w / f)))
    r_grid = radius * length_scale(image) / f
    slant = float(rng.uniform(-20.0, 20.0))
    dots = _flake_dots(grid, count, r_grid, rng)  # (gh, gw) f32
    length = 4.0 * r_grid + 1.0
    streak = line_kernel(length, 90.0 + slant) * (0.9 * length / (2.0 * r_grid + 1.0))  # peak ~ 0.9
    flakes = np.clip(cv2.filter2D(dots, -1, streak), 0.0, 1.0)
    flakes = cv2.resize(flakes, (w, h), interpolation=cv2.INTER_LINEAR)
    return blend(cv2.LUT(image, _haze_table(haze)), SNOW_WHITE, flakes)


def _flake_dots(grid, count: int, r_grid: float, rng: np.random.Generator) -> np.ndarray:
    """The first `count` of SNOW_MAX_FLAKES drawn flakes as soft disks (a quarter near: radius x2)."""
    gh, gw = grid
    xy = rng.uniform([0, 0], [gw, gh], size=(SNOW_MAX_FLAKES, 2))
    value = rng.uniform(0.6, 1.0, size=SNOW_MAX_FLAKES)
    near = rng.random(SNOW_MAX_FLAKES) < 0.25
    layer = np.zeros(grid, np.float32)
    one = 1 << _SHIFT
    for i in range(min(count, SNOW_MAX_FLAKES)):
        r = (2.0 if near[i] else 1.0) * r_grid
        cv2.circle(layer, (int(xy[i, 0] * one), int(xy[i, 1] * one)), max(1, int(r * one)), float(value[i]), -1,
                   cv2.LINE_AA, _SHIFT)
    return layer


def _haze_table(haze: float) -> np.ndarray:
    """Per-channel LUT v -> v (1 - haze) + SNOW_WHITE * haze. (256, 1, 3) uint8"""
    table = _LEVELS[:, None] * (1.0 - haze) + np.asarray(SNOW_WHITE, np.float32)[None, :] * haze
    return np.clip(np.rint(table), 0, 255).astype(np.uint8).reshape(256, 1, 3)


SPECS = (
    CorruptionType("color_quant", "weather", color_quant, (32, 16, 11, 8, 4), "levels per channel",
                   "colour quantisation (nuScenes-C Color Quant)", random=False),
    CorruptionType("fog", "weather", fog, (.36, .51, .69, .92, 1.2), "fog beta (mean opacity .3-.7)",
                   "fractal haze towards a blue-grey airlight"),
    CorruptionType("snow", "weather", snow, ((500, .7, .10), (900, .8, .16), (1400, .9, .22),
                                             (2100, 1.0, .28), (3000, 1.1, .34)),
                   "flakes/radius ref px/haze", "snow haze and falling flakes"),
)
