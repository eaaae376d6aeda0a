"""Noise family: Gaussian, shot (Poisson) and impulse (salt and pepper), independent per channel.

Tables are ImageNet-C's: Gaussian sigma on x/255 .08 .12 .18 .26 .38; shot-noise photon scale c
60 25 12 5 3 (Poisson(x c) / c for x in [0, 1]); impulse amount .03 .06 .09 .17 .27 (fraction of
channel values hit, half salt, half pepper). Noise is per pixel, so it is not size-scaled.
Every one of the H x W x 3 values gets its own draw (no OpenCV scalar-on-channel-0 pitfall).
"""
from __future__ import annotations

import cv2
import numpy as np

from .base import CorruptionType, noise_bytes, normal_table, random_bytes, strips


def gaussian_noise(image: np.ndarray, sigma: float, rng: np.random.Generator, previous=None) -> np.ndarray:
    """x + N(0, (sigma * 255)^2) per value, rounded and saturated to 0..255."""
    h, w = image.shape[:2]
    ab = noise_bytes(rng, image.shape)  # (2, H, W, 3)
    table = normal_table(sigma * 255.0, np.int16)  # each byte's half, in 0..255 levels
    out = np.empty_like(image)
    for rows in strips(h, w):
        noise = cv2.add(cv2.LUT(ab[0, rows], table), cv2.LUT(ab[1, rows], table))  # (r, W, 3) int16
        out[rows] = cv2.add(image[rows], noise, dtype=cv2.CV_8U)
    return out


def shot_noise(image: np.ndarray, photons: float, rng: np.random.Generator, previous=None) -> np.ndarray:
    """Poisson(x * photons) / photons (x in [0, 1]) by its Gaussian approximation.

    Mean x and variance x / photons per value, i.e. x + sqrt(x / photons) * z: the exact Poisson
    law is 6x slower to sample at 1600x900 and differs visibly only where x * photons < ~5.
    """
    h, w = image.shape[:2]
    ab = noise_bytes(rng, image.shape)  # (2, H, W, 3)
    sd_table = np.sqrt(np.arange(256, dtype=np.float32) * (255.0 / photons))  # sd in 0..255 units
    half = normal_table()
    out = np.empty_like(image)
    for rows in strips(h, w):
        z = cv2.add(cv2.LUT(ab[0, rows], half), cv2.LUT(ab[1, rows], half))  # (r, W, 3) f32
        noise = cv2.multiply(cv2.LUT(image[rows], sd_table), z)
        out[rows] = cv2.add(image[rows], noise, dtype=cv2.CV_8U)
    return out


def impulse_noise(image: np.ndarray, amount: float, rng: np.random.Generator, previous=None) -> np.ndarray:
    """Set a fraction `amount` of channel values to 0 or 255 (equally likely)."""
    h, w = image.shape[:2]
    u = random_bytes(rng, h * w * 6).view(np.uint16).reshape(h, w * 3)  # one draw per channel value
    # (u >> 1) < n  <=>  u < 2n: the hit set grows with `amount` for one draw; the low bit picks
    # salt or pepper. 2-D views keep cv2 from treating the 3 channels as one (channel-0 pitfall).
    hit = cv2.compare(u, 2 * int(round(amount * 32768)), cv2.CMP_LT)  # (H, 3W) 0/255
    value = cv2.multiply(cv2.bitwise_and(u, 1), 255, dtype=cv2.CV_8U)  # 0 or 255
    out = image.copy()
    cv2.copyTo(value, hit, out.reshape(h, w * 3))
    return out


SPECS = (
    CorruptionType("gaussian_noise", "noise", gaussian_noise, (.08, .12, .18, .26, .38), "sigma on x/255",
                   "additive Gaussian noise per channel value (ImageNet-C)"),
    CorruptionType("shot_noise", "noise", shot_noise, (60, 25, 12, 5, 3), "photons at x=1",
                   "signal-dependent Poisson (shot) noise, Gaussian approximation (ImageNet-C)"),
    CorruptionType("impulse_noise", "noise", impulse_noise, (.03, .06, .09, .17, .27), "fraction of values",
                   "salt and pepper on individual channel values (ImageNet-C)"),
)
