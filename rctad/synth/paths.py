"""Dense 2D polylines parameterised by arc length: lane centre lines, routes, walkways.

A `Path2D` holds points (N, 2) in the global (map) frame and their cumulative arc length (N,).
Offsets are to the left of the direction of travel (negative = right), as in the ego frame (y left).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Path2D:
    pts: np.ndarray  # (N, 2)

    def __post_init__(self) -> None:
        self.pts = np.asarray(self.pts, dtype=np.float64)
        seg = np.linalg.norm(np.diff(self.pts, axis=0), axis=1)
        self.s = np.concatenate([[0.0], np.cumsum(seg)])  # (N,)

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def xy(self, s) -> np.ndarray:
        """Points at arc lengths s (M,) -> (M, 2), clamped to the ends."""
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        return np.stack([np.interp(s, self.s, self.pts[:, 0]), np.interp(s, self.s, self.pts[:, 1])], axis=-1)

    def yaw(self, s) -> np.ndarray:
        """Heading (radians) at arc lengths s (M,), from a central difference of +-0.5 m."""
        s = np.asarray(s, dtype=np.float64)
        a, b = self.xy(s - 0.5), self.xy(s + 0.5)
        d = b - a
        return np.arctan2(d[..., 1], d[..., 0])

    def normals(self) -> np.ndarray:
        """(N, 2) unit left normals at the points."""
        t = np.gradient(self.pts, axis=0)
        t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-9)
        return np.stack([-t[:, 1], t[:, 0]], axis=1)

    def offset(self, d: float) -> "Path2D":
        """Parallel path at lateral offset d (m, left positive)."""
        return Path2D(self.pts + d * self.normals())

    def reversed(self) -> "Path2D":
        return Path2D(self.pts[::-1].copy())

    def trimmed(self, start: float, end: float) -> "Path2D":
        """Sub-path from arc length `start` to `length - end`, resampled every ~1 m."""
        return self.resampled(start, self.length - end)

    def resampled(self, s0: float = 0.0, s1: float | None = None, step: float = 1.0) -> "Path2D":
        s1 = self.length if s1 is None else s1
        n = max(2, int(np.ceil((s1 - s0) / step)) + 1)
        return Path2D(self.xy(np.linspace(s0, s1, n)))

    def curvature(self, s) -> np.ndarray:
        """|d yaw / d s| at arc lengths s, over a 2 m window."""
        s = np.asarray(s, dtype=np.float64)
        dy = np.angle(np.exp(1j * (self.yaw(s + 1.0) - self.yaw(s - 1.0))))
        return np.abs(dy) / 2.0

    def project(self, p) -> float:
        """Arc length of the path point nearest to p (2,)."""
        i = int(np.argmin(np.sum((self.pts - np.asarray(p)) ** 2, axis=1)))
        return float(self.s[i])


def concat(paths: list[Path2D]) -> Path2D:
    """Join paths end to start (the shared point is kept once)."""
    parts = [paths[0].pts] + [p.pts[1:] if np.allclose(p.pts[0], paths[i].pts[-1], atol=1e-6) else p.pts
                              for i, p in enumerate(paths[1:])]
    return Path2D(np.concatenate(parts, axis=0))


def straight(p0, p1, step: float = 1.0) -> Path2D:
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    n = max(2, int(np.ceil(np.linalg.norm(p1 - p0) / step)) + 1)
    return Path2D(p0 + np.linspace(0, 1, n)[:, None] * (p1 - p0))


def arc(center, radius: float, a0: float, a1: float, step: float = 1.0) -> Path2D:
    """Circular arc from angle a0 to a1 (radians, counter-clockwise if a1 > a0)."""
    n = max(3, int(np.ceil(abs(a1 - a0) * radius / step)) + 1)
    a = np.linspace(a0, a1, n)
    return Path2D(np.asarray(center, float) + radius * np.stack([np.cos(a), np.sin(a)], axis=1))


def bezier_connector(p0, h0: float, p1, h1: float, step: float = 1.0) -> Path2D:
    """Cubic Bezier from pose (p0, heading h0) to (p1, h1): an intersection connector.

    Handle length approximates a circular arc for 90-degree turns (0.5523 r) and a third of the
    chord for straight crossings.
    """
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    chord = float(np.linalg.norm(p1 - p0))
    turn = abs(np.angle(np.exp(1j * (h1 - h0))))
    k = chord / 3 if turn < 0.3 else 0.5523 * chord / np.sqrt(2.0)
    c0 = p0 + k * np.array([np.cos(h0), np.sin(h0)])
    c1 = p1 - k * np.array([np.cos(h1), np.sin(h1)])
    t = np.linspace(0, 1, max(4, int(np.ceil(chord * 1.3 / step)) + 1))[:, None]
    pts = (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * c0 + 3 * (1 - t) * t ** 2 * c1 + t ** 3 * p1
    return Path2D(pts)


def strip_polygon(path: Path2D, left: float, right: float) -> np.ndarray:
    """Closed polygon (2N, 2) between lateral offsets `right` < `left` along a path."""
    a = path.offset(left).pts
    b = path.offset(right).pts
    return np.concatenate([b, a[::-1]], axis=0)
