"""Footprint overlap over time (separating-axis test), used to keep agents from colliding."""
from __future__ import annotations

import numpy as np


def footprints(poses: np.ndarray, wl: tuple[float, float], margin: float = 0.0) -> np.ndarray:
    """(T, 3) x, y, yaw and (w, l) -> (T, 4, 2) rectangle corners, grown by `margin` on each side."""
    w, l = wl[0] + 2 * margin, wl[1] + 2 * margin
    x = np.array([l, -l, -l, l]) / 2
    y = np.array([w, w, -w, -w]) / 2
    c, s = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
    return np.stack([c * x - s * y + poses[:, 0:1], s * x + c * y + poses[:, 1:2]], axis=-1)


def _axes(rects: np.ndarray) -> np.ndarray:
    """(..., 4, 2) -> (..., 2, 2) unit edge normals."""
    e = rects[..., [1, 2], :] - rects[..., [0, 1], :]
    e = e / np.maximum(np.linalg.norm(e, axis=-1, keepdims=True), 1e-9)
    return np.stack([-e[..., 1], e[..., 0]], axis=-1)


def overlaps(many: np.ndarray, one: np.ndarray) -> np.ndarray:
    """Rectangles (K, T, 4, 2) against (T, 4, 2) -> (K, T) bool, True where they intersect."""
    if len(many) == 0:
        return np.zeros((0, one.shape[0]), dtype=bool)
    one_b = np.broadcast_to(one, many.shape)
    axes = np.concatenate([_axes(many), _axes(one_b)], axis=-2)          # (K, T, 4, 2)
    pa = np.einsum("ktpd,ktad->ktap", many, axes)                          # (K, T, 4 axes, 4 pts)
    pb = np.einsum("ktpd,ktad->ktap", one_b, axes)
    separated = (pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))      # (K, T, 4)
    return ~separated.any(-1)


class Occupancy:
    """Accepted footprints over the scene's key frames; `try_add` refuses a colliding newcomer."""

    def __init__(self, n_steps: int) -> None:
        self.rects = np.zeros((0, n_steps, 4, 2))

    def free(self, rects: np.ndarray) -> bool:
        return not overlaps(self.rects, rects).any()

    def add(self, rects: np.ndarray) -> None:
        self.rects = np.concatenate([self.rects, rects[None]], axis=0)

    def try_add(self, rects_list: list[np.ndarray]) -> bool:
        if all(self.free(r) for r in rects_list):
            for r in rects_list:
                self.add(r)
            return True
        return False
