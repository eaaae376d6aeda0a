"""Positions in a path's own frame: arc length s along it and lateral offset l (left positive).

Used by the car-following rule (drive.py) to find who is ahead of a vehicle in its lane. A point
farther than `reach` from the path gets l = +-inf (not near the path at all), so a road across town
that happens to pass the route's end is never taken for a leader.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from rctad.synth.collide import footprints
from rctad.synth.paths import Path2D

FAR = np.inf


def project(path: Path2D, xy: np.ndarray, reach: float = 12.0) -> tuple[np.ndarray, np.ndarray]:
    """Points (M, 2) -> arc length s (M,) and signed lateral offset l (M,) of their nearest path point.

    The nearest path vertex (a k-d tree) and the two segments beside it give the foot point; points
    beyond the path's ends are extrapolated along the end segments (s < 0 or s > length).
    """
    xy = np.asarray(xy, float).reshape(-1, 2)
    _, v = _tree(path).query(xy)                                             # (M,) nearest vertex
    n_seg = len(path.pts) - 1
    best_s, best_l, best_d = np.zeros(len(xy)), np.zeros(len(xy)), np.full(len(xy), np.inf)
    for seg in (np.clip(v - 1, 0, n_seg - 1), np.clip(v, 0, n_seg - 1)):
        a, b = path.pts[seg], path.pts[seg + 1]                              # (M, 2)
        length = np.maximum(np.linalg.norm(b - a, axis=1), 1e-9)
        u = (b - a) / length[:, None]
        rel = xy - a
        t = np.einsum("md,md->m", rel, u)
        t = np.clip(t, np.where(seg == 0, -np.inf, 0.0), np.where(seg == n_seg - 1, np.inf, length))
        dist = np.linalg.norm(rel - t[:, None] * u, axis=1)
        better = dist < best_d
        best_d = np.where(better, dist, best_d)
        best_s = np.where(better, path.s[seg] + t, best_s)
        best_l = np.where(better, u[:, 0] * rel[:, 1] - u[:, 1] * rel[:, 0], best_l)
    l = np.where(best_d <= reach, best_l, np.copysign(FAR, best_l + 1e-12))
    return best_s, l


def _tree(path: Path2D) -> cKDTree:
    tree = getattr(path, "_kdtree", None)
    if tree is None:
        tree = cKDTree(path.pts)
        path._kdtree = tree
    return tree


def footprint_bounds(path: Path2D, poses: np.ndarray, wl: tuple[float, float]) -> np.ndarray:
    """(T, 3) poses of a box of size (w, l) -> (T, 4) s_min, s_max, l_min, l_max of its corners on `path`."""
    corners = footprints(np.asarray(poses, float), wl)                      # (T, 4, 2)
    s, l = project(path, corners.reshape(-1, 2))
    s, l = s.reshape(-1, 4), l.reshape(-1, 4)
    return np.stack([s.min(1), s.max(1), l.min(1), l.max(1)], axis=1)


def speed_along(bounds: np.ndarray, dt: float = 0.5) -> np.ndarray:
    """(T, 4) footprint bounds at key frames dt apart -> (T,) speed of the footprint's middle along the path
    (0 where it is far from the path)."""
    mid = (bounds[:, 0] + bounds[:, 1]) / 2
    mid = np.where(np.isfinite(mid), mid, 0.0)
    return np.gradient(mid, dt) if len(mid) > 1 else np.zeros(len(mid))
