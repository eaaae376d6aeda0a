"""LIDAR_TOP sweeps ray-cast against the synthetic world.

A 32-beam spinning lidar like the nuScenes HDL-32E (elevations -30.67 .. +10.67 degrees, 1084
azimuth steps, 80 m range) is cast against the ground plane and every box (agents and buildings,
slab test in each box frame, only over the azimuth columns a box covers). Points are returned in the
LIDAR_TOP frame as float32 (N, 5): x, y, z, intensity, ring index, with the id of what each point
hit (agent index + 1, negative for buildings, 0 for ground), so `num_lidar_pts` is a real count.
"""
from __future__ import annotations

import numpy as np

from rctad.synth.exact import POS, cos_sin, rotate, snap
from rctad.synth.faces import Solid

N_BEAMS, N_AZIMUTH, MAX_RANGE = 32, 1084, 80.0
_ELEV = np.deg2rad(np.linspace(-30.67, 10.67, N_BEAMS))
_AZ = np.linspace(-np.pi, np.pi, N_AZIMUTH, endpoint=False)


def _directions() -> np.ndarray:
    """(N_BEAMS, N_AZIMUTH, 3) unit ray directions in the lidar frame."""
    elev = np.array([cos_sin(e) for e in _ELEV])                        # (B, 2) cos, sin (C library)
    az = np.array([cos_sin(a) for a in _AZ])                            # (A, 2)
    ce, se = elev[:, :1], elev[:, 1:]
    return np.stack([ce * az[None, :, 0], ce * az[None, :, 1], np.repeat(se, N_AZIMUTH, 1)], -1)


_DIRS = _directions()


def _columns(solid: Solid, origin: np.ndarray, yaw0: float) -> np.ndarray:
    """Azimuth columns (in the sensor's own azimuth) that the box's footprint covers."""
    w, l = solid.wlh[0], solid.wlh[1]
    c, s = np.cos(solid.yaw), np.sin(solid.yaw)
    x = np.array([l, -l, -l, l]) / 2
    y = np.array([w, w, -w, -w]) / 2
    corners = np.stack([c * x - s * y, s * x + c * y], 1) + solid.center[:2] - origin[:2]
    az = np.arctan2(corners[:, 1], corners[:, 0]) - yaw0
    mid = np.angle(np.exp(1j * az).mean())
    half = np.abs(np.angle(np.exp(1j * (az - mid)))).max() + 2 * np.pi / N_AZIMUTH
    step = 2 * np.pi / N_AZIMUTH
    first = int(np.floor((mid - half + np.pi) / step))
    return np.arange(first, first + int(np.ceil(2 * half / step)) + 1) % N_AZIMUTH


def _to_box(c: float, sn: float, v: np.ndarray) -> np.ndarray:
    """Global vectors (M, 3) into the frame of a box of yaw (cos c, sin sn), elementwise (no BLAS)."""
    x, y = v[:, 0], v[:, 1]
    return np.stack([x * c + y * sn, y * c - x * sn, v[:, 2]], 1)


def _slab(origin_local: np.ndarray, dirs_local: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Entry distance of rays (M, 3) from one origin into an axis-aligned box (inf: miss)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / dirs_local
        t1 = (-half - origin_local) * inv
        t2 = (half - origin_local) * inv
    tn = np.nanmax(np.minimum(t1, t2), axis=1)
    tf = np.nanmin(np.maximum(t1, t2), axis=1)
    hit = (tn <= tf) & (tn > 0)
    return np.where(hit, tn, np.inf)


def cast(lidar_to_global: np.ndarray, solids: list[Solid], rng: np.random.Generator,
         ground_intensity=None) -> tuple[np.ndarray, np.ndarray]:
    """One sweep: points (N, 5) float32 in the lidar frame and hit ids (N,) int32."""
    rot, origin = snap(lidar_to_global[:3, :3]), snap(lidar_to_global[:3, 3], POS)
    dirs = rotate(rot, _DIRS)                                                # (B, A, 3) global
    yaw0 = float(np.arctan2(rot[1, 0], rot[0, 0]))
    t = np.full((N_BEAMS, N_AZIMUTH), np.inf)
    ident = np.zeros((N_BEAMS, N_AZIMUTH), np.int32)
    down = dirs[..., 2] < -1e-6
    t[down] = origin[2] / -dirs[..., 2][down]
    for s in solids:
        if np.hypot(*(s.center[:2] - origin[:2])) - max(s.wlh[:2]) > MAX_RANGE:
            continue
        cols = _columns(s, origin, yaw0)
        c, sn = cos_sin(s.yaw)
        o = _to_box(c, sn, (origin - snap(s.center, POS))[None])[0]
        d = _to_box(c, sn, dirs[:, cols].reshape(-1, 3))
        half = np.array([s.wlh[1] / 2, s.wlh[0] / 2, s.wlh[2] / 2])
        th = _slab(o, d, half).reshape(N_BEAMS, len(cols))
        sub_t = t[:, cols]
        closer = th < sub_t
        t[:, cols] = np.where(closer, th, sub_t)
        ident[:, cols] = np.where(closer, s.ident, ident[:, cols])
    keep = (t < MAX_RANGE) & (rng.random(t.shape) > 0.05)
    noise = rng.normal(0, 0.02, t.shape)
    noise = np.where(ident != 0, np.abs(noise) + 1e-3, noise)     # object returns stay inside their box
    dist = (t + noise)[keep]
    pts_lidar = _DIRS[keep] * dist[:, None]                                  # (N, 3) lidar frame
    ids = ident[keep]
    ring = np.nonzero(keep)[0].astype(np.float32)
    intensity = np.where(ids > 0, 40.0, np.where(ids < 0, 25.0, 8.0)) + rng.uniform(0, 6, len(ids))
    if ground_intensity is not None:
        g = ids == 0
        if g.any():
            gp = origin + (dirs[keep][g] * dist[g][:, None])
            intensity[g] = ground_intensity(gp[:, :2])
    out = np.concatenate([snap_mm(pts_lidar), intensity[:, None], ring[:, None]], axis=1)
    return out.astype(np.float32), ids.astype(np.int32)


def snap_mm(xyz: np.ndarray) -> np.ndarray:
    """Points to whole millimetres before the float32 cast: a last-bit difference upstream almost never
    moves a value across a millimetre, where it would often move it across a float32 step."""
    return np.rint(xyz * 1000.0) / 1000.0
