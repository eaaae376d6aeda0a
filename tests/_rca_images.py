"""Procedurally drawn street-like camera frames and simple corruptions, for the clarity calibration.

Shared by tests/model/test_rca.py and benchmarks/rca_overhead.py (no files, seeded).
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from rctad.model.rca.cues import IMAGENET_MEAN, IMAGENET_STD


def street_frame(rng: np.random.Generator, cams: int = 6, hw=(96, 256)) -> torch.Tensor:
    """(cams, 3, H, W) in [0, 1]: sky gradient, road with lane marks, textured boxes, mild sensor noise."""
    H, W = hw
    out = np.empty((cams, 3, H, W), dtype=np.float32)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    for c in range(cams):
        sky = np.array([0.45, 0.6, 0.85]) * rng.uniform(0.7, 1.1)
        img = np.ones((3, H, W), np.float32) * sky[:, None, None] * (1 - 0.3 * yy / H)
        horizon = int(H * rng.uniform(0.35, 0.5))
        road = rng.uniform(0.25, 0.4)
        img[:, horizon:] = road + 0.03 * rng.standard_normal((1, H - horizon, W))
        for _ in range(rng.integers(2, 5)):                       # lane marks
            x0 = rng.integers(0, W)
            mask = (np.abs(xx - x0 - (yy - horizon) * rng.uniform(-1, 1)) < 2) & (yy > horizon)
            img[:, mask] = 0.9
        for _ in range(rng.integers(3, 8)):                       # objects / buildings with texture
            h, w = rng.integers(8, H // 2), rng.integers(10, W // 3)
            y0, x0 = rng.integers(0, H - h), rng.integers(0, W - w)
            color = rng.uniform(0.05, 0.95, 3)
            tex = 0.08 * rng.standard_normal((1, h, w))
            img[:, y0:y0 + h, x0:x0 + w] = np.clip(color[:, None, None] + tex, 0, 1)
        out[c] = img
    t = torch.from_numpy(out)
    t = F.avg_pool2d(F.pad(t, (1, 1, 1, 1), mode="replicate"), 3, stride=1) * 0.5 + t * 0.5  # lens softness
    gen = torch.Generator().manual_seed(int(rng.integers(1 << 31)))
    return (t + 0.008 * torch.randn(t.shape, generator=gen)).clamp(0, 1)


def normalise(rgb: torch.Tensor) -> torch.Tensor:
    mean = torch.tensor(IMAGENET_MEAN).view(3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(3, 1, 1)
    return (rgb - mean) / std


def _gauss_blur(x: torch.Tensor, sigma: float) -> torch.Tensor:
    r = int(3 * sigma)
    k = torch.exp(-torch.arange(-r, r + 1).float() ** 2 / (2 * sigma ** 2))
    k = k / k.sum()
    n = x.shape[0] * x.shape[1]
    y = x.reshape(n, 1, *x.shape[2:])
    y = F.conv2d(F.pad(y, (r, r, 0, 0), mode="replicate"), k.view(1, 1, 1, -1))
    y = F.conv2d(F.pad(y, (0, 0, r, r), mode="replicate"), k.view(1, 1, -1, 1))
    return y.reshape(x.shape)


def _motion_blur(x: torch.Tensor, length: int) -> torch.Tensor:
    n = x.shape[0] * x.shape[1]
    y = x.reshape(n, 1, *x.shape[2:])
    k = torch.ones(1, 1, 1, length) / length
    y = F.conv2d(F.pad(y, (length // 2, length - 1 - length // 2, 0, 0), mode="replicate"), k)
    return y.reshape(x.shape)


def corrupt(rgb: torch.Tensor, kind: str, seed: int = 0) -> torch.Tensor:
    """Badly corrupted version of (cams, 3, H, W) [0, 1] images."""
    gen = torch.Generator().manual_seed(seed)
    if kind == "gaussian_blur":
        return _gauss_blur(rgb, 4.0)
    if kind == "motion_blur":
        return _motion_blur(rgb, 15)
    if kind == "gaussian_noise":
        return (rgb + 0.18 * torch.randn(rgb.shape, generator=gen)).clamp(0, 1)
    if kind == "brightness":
        return (rgb + 0.5).clamp(0, 1)
    if kind == "low_light":
        dark = (rgb * 0.2) ** 2 / 0.2
        return (dark + 0.03 * torch.randn(rgb.shape, generator=gen)).clamp(0, 1)
    if kind == "contrast":
        m = rgb.mean(dim=(1, 2, 3), keepdim=True)
        return (rgb - m) * 0.1 + m
    if kind == "camera_crash":
        return torch.zeros_like(rgb)
    raise ValueError(kind)


CORRUPTIONS = ("gaussian_blur", "motion_blur", "gaussian_noise", "brightness", "low_light",
               "contrast", "camera_crash")
