"""Exposure family: over-exposure, low light with sensor noise, contrast loss, a wrong gamma.

Anchors: brightness is ImageNet-C's HSV value shift (+.1 .. +.5; nuScenes-C uses .2/.4/.5, our
severities 2/4/5). Low light follows nuScenes-C's recipe (darken to [0, c] in a gamma-2 linear
space, then Poisson and Gaussian sensor noise) with c = .4/.3/.2 at our severities 2/4/5 and
.5/.35 interpolated at 1/3. Contrast is ImageNet-C's factor around the per-channel mean
(.4 .. .05). All four are per-pixel maps; none is size-scaled.
"""
from __future__ import annotations

import cv2
import numpy as np

from .base import CorruptionType, noise_bytes, normal_table, strips

_LEVELS = np.arange(256, dtype=np.float32)
LOW_LIGHT_PHOTONS = 400.0  # expected photo-electrons at full scale (x = 1) before darkening
LOW_LIGHT_READ_NOISE = 0.004  # read-noise sigma in linear units of full scale


def _lut(values: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(values), 0, 255).astype(np.uint8)


def brightness(image: np.ndarray, shift: float, rng: np.random.Generator, previous=None) -> np.ndarray:
    """Over-exposure: HSV value V -> min(V + shift * 255, 255), hue and saturation kept."""
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)  # (H, W, 3) uint8, V in channel 2
    table = np.stack([_LEVELS, _LEVELS, _LEVELS + shift * 255.0], axis=1)  # (256, 3)
    hsv = cv2.LUT(hsv, _lut(table).reshape(256, 1, 3))
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)


def low_light(image: np.ndarray, c: float, rng: np.random.Generator, previous=None) -> np.ndarray:
    """Under-exposure: linear light l = (x/255)^2 scaled to c*l, plus shot and read noise, re-encoded.

    Shot noise is Poisson with LOW_LIGHT_PHOTONS electrons at full scale (Gaussian approximation,
    variance c*l / photons); read noise is Gaussian with sigma LOW_LIGHT_READ_NOISE.
    """
    h, w = image.shape[:2]
    mean = (c * (_LEVELS / 255.0) ** 2).astype(np.float32)  # (256,) linear light after darkening
    sd = np.sqrt(mean / LOW_LIGHT_PHOTONS + LOW_LIGHT_READ_NOISE ** 2).astype(np.float32)
    ab = noise_bytes(rng, image.shape)  # (2, H, W, 3)
    half = normal_table()
    out = np.empty_like(image)
    for rows in strips(h, w):
        z = cv2.add(cv2.LUT(ab[0, rows], half), cv2.LUT(ab[1, rows], half))  # (r, W, 3) f32
        lin = cv2.add(cv2.LUT(image[rows], mean), cv2.multiply(cv2.LUT(image[rows], sd), z))
        np.maximum(lin, 0.0, out=lin)
        out[rows] = cv2.convertScaleAbs(cv2.sqrt(lin), alpha=255.0)  # gamma 2 back; >= 0: round, saturate
    return out


def contrast(image: np.ndarray, factor: float, rng: np.random.Generator, previous=None) -> np.ndarray:
    """(x - mean) * factor + mean, with the mean of each channel over the image."""
    means = np.array(cv2.mean(image)[:3])  # (3,) per-channel means
    table = (_LEVELS[:, None] - means[None, :]) * factor + means[None, :]  # (256, 3)
    return cv2.LUT(image, _lut(table).reshape(256, 1, 3))


def gamma(image: np.ndarray, g: float, rng: np.random.Generator, previous=None) -> np.ndarray:
    """Tone-curve error: 255 * (x / 255)^g (g > 1 crushes shadows and mid-tones, keeps white)."""
    return cv2.LUT(image, _lut(255.0 * (_LEVELS / 255.0) ** g))


SPECS = (
    CorruptionType("brightness", "exposure", brightness, (.1, .2, .3, .4, .5), "HSV V shift",
                   "over-exposure: HSV value raised (ImageNet-C / nuScenes-C)", random=False),
    CorruptionType("low_light", "exposure", low_light, (.5, .4, .35, .3, .2), "light scale c",
                   "under-exposure with shot and read noise (nuScenes-C recipe)"),
    CorruptionType("contrast", "exposure", contrast, (.4, .3, .2, .1, .05), "contrast factor",
                   "contrast reduced around the channel means (ImageNet-C)", random=False),
    CorruptionType("gamma", "exposure", gamma, (1.5, 2.0, 2.5, 3.0, 4.0), "gamma exponent",
                   "wrong tone curve: x^g darkens shadows and mid-tones", random=False),
)
