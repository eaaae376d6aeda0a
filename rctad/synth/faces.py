"""Shaded, banded box faces of one object as polygons in a camera frame, clipped at the near plane.

An object is an oriented box on the ground (global frame) whose vertical faces are split into
horizontal colour bands (`classes.Look`); only faces turned towards the camera are emitted. The
polygons are clipped against z >= NEAR in the camera frame (Sutherland-Hodgman), projected with the
intrinsic matrix, then clipped to a guard band around the image so pixel coordinates stay small.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rctad.synth.exact import cos_sin, rotate

NEAR = 0.1


@dataclass
class Solid:
    center: np.ndarray          # (3,) global, box centre
    wlh: tuple
    yaw: float
    fractions: tuple            # band tops as fractions of the height, ascending, last = 1
    colours: tuple              # (n_bands,) RGB
    top: tuple                  # RGB
    ident: int                  # instance-mask value


def clip_halfplane(poly: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """Keep the part of polygon (N, D) where normal . p + offset >= 0."""
    if len(poly) == 0:
        return poly
    d = poly @ normal + offset
    out = []
    n = len(poly)
    for i in range(n):
        j = (i + 1) % n
        if d[i] >= 0:
            out.append(poly[i])
        if (d[i] >= 0) != (d[j] >= 0):
            t = d[i] / (d[i] - d[j])
            out.append(poly[i] + t * (poly[j] - poly[i]))
    return np.array(out) if out else np.zeros((0, poly.shape[1]))


def footprint(center, wl, yaw) -> np.ndarray:
    """(4, 2) corners counter-clockwise (front-left, rear-left, rear-right, front-right)."""
    w, l = wl
    x = np.array([l, -l, -l, l]) / 2
    y = np.array([w, w, -w, -w]) / 2
    c, s = cos_sin(yaw)                   # the C library's, not numpy's CPU-dependent loop
    return np.stack([c * x - s * y, s * x + c * y], axis=1) + np.asarray(center[:2])


def closest_distance(solid: Solid, point_xy: np.ndarray) -> float:
    """Distance in the ground plane from a point to the box footprint (0 inside)."""
    c, s = cos_sin(solid.yaw)
    d = point_xy - solid.center[:2]
    lx, ly = c * d[0] + s * d[1], -s * d[0] + c * d[1]
    w, l = solid.wlh[0], solid.wlh[1]
    qx, qy = max(abs(lx) - l / 2, 0.0), max(abs(ly) - w / 2, 0.0)
    return float(np.hypot(qx, qy))


def project(cam_pts: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Camera-frame points (..., 3) in front of the camera -> pixels (..., 2), elementwise (no BLAS)."""
    x, y = cam_pts[..., 0] / cam_pts[..., 2], cam_pts[..., 1] / cam_pts[..., 2]
    return np.stack([(x * k[0, 0] + y * k[0, 1]) + k[0, 2], (x * k[1, 0] + y * k[1, 1]) + k[1, 2]], -1)


def outside_view(cam_pts: np.ndarray, k: np.ndarray, hw: tuple[int, int]) -> bool:
    """True when camera-frame points (N, 3), all in front of the camera, project to one side off-image."""
    if cam_pts[:, 2].min() < NEAR:
        return False
    uv = project(cam_pts, k)
    h, w = hw
    return bool(uv[:, 0].max() < 0 or uv[:, 0].min() > w or uv[:, 1].max() < 0 or uv[:, 1].min() > h)


def visible_faces(solid: Solid, cam_pos: np.ndarray, global_to_cam: np.ndarray, k: np.ndarray,
                  hw: tuple[int, int]) -> list[tuple]:
    """Faces turned to the camera as (outward normal (3,), whole-face pixel polygon, [(band pixel
    polygon, colour)]) triples; nothing for a box wholly behind the camera or off the image."""
    w, l, h = solid.wlh
    fp = footprint(solid.center, (w, l), solid.yaw)                     # (4, 2)
    z0 = solid.center[2] - h / 2
    levels = z0 + h * np.concatenate([[0.0], np.asarray(solid.fractions, float)])
    pts = np.concatenate([np.repeat(fp[None], len(levels), 0),
                          np.repeat(levels[:, None, None], 4, 1)], axis=2)  # (L, 4, 3)
    cam = rotate(global_to_cam[:3, :3], pts) + global_to_cam[:3, 3]
    if cam[..., 2].max() < NEAR or outside_view(cam[[0, -1]].reshape(-1, 3), k, hw):
        return []
    fast = cam[..., 2].min() >= NEAR
    if fast:
        uv_all = project(cam, k)                                        # (L, 4, 2)
        fast = uv_all.min() > -2 * max(hw) and uv_all[..., 0].max() < 3 * hw[1] and uv_all[..., 1].max() < 3 * hw[0]

    def poly(rows, cols):
        if fast:
            return uv_all[rows, cols]
        return project_polygon(cam[rows, cols], k, hw)

    out = []
    top = len(levels) - 1
    for f in range(4):
        g = (f + 1) % 4
        edge = fp[g] - fp[f]
        nrm = np.array([edge[1], -edge[0], 0.0]) / max(np.linalg.norm(edge), 1e-9)
        if np.dot(nrm[:2], cam_pos[:2] - (fp[f] + fp[g]) / 2) <= 0:
            continue
        bands = [(poly([b, b, b + 1, b + 1], [f, g, g, f]), solid.colours[b]) for b in range(top)]
        out.append((nrm, poly([0, 0, top, top], [f, g, g, f]), bands))
    if cam_pos[2] > levels[-1]:
        roof = poly([top] * 4, [3, 2, 1, 0])
        out.append((np.array([0.0, 0.0, 1.0]), roof, [(roof, solid.top)]))
    return out


def project_polygon(poly_cam: np.ndarray, k: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """Camera-frame polygon (N, 3) -> pixel polygon (M, 2), clipped at NEAR and to a guard band."""
    if poly_cam[:, 2].min() < NEAR:
        poly_cam = clip_halfplane(poly_cam, np.array([0.0, 0.0, 1.0]), -NEAR)
        if len(poly_cam) < 3:
            return np.zeros((0, 2))
    uv = project(poly_cam, k)
    h, w = hw
    if uv.min() < -2 * max(h, w) or uv[:, 0].max() > 3 * w or uv[:, 1].max() > 3 * h:
        for nrm, off in (((1, 0), w), ((-1, 0), 2 * w), ((0, 1), h), ((0, -1), 2 * h)):
            uv = clip_halfplane(uv, np.array(nrm, float), float(off))
            if len(uv) < 3:
                return np.zeros((0, 2))
    if uv[:, 0].max() < 0 or uv[:, 0].min() > w or uv[:, 1].max() < 0 or uv[:, 1].min() > h:
        return np.zeros((0, 2))
    return uv
