"""Camera images of the synthetic world, rendered by projecting it, with a per-pixel instance mask.

Ground: every pixel's ray is intersected with the ground plane once per camera (the world is flat
and the rig is rigid), giving an ego-frame ground point; per frame an affine map takes those points
to the location's ground texture, sampled with `cv2.remap`. Rays that miss the ground see a sky
gradient; distance haze blends both. Objects (agents and buildings) are banded, Lambert-shaded boxes
drawn far to near (painter's algorithm on the footprint's closest distance to the camera), with
back faces culled and polygons clipped at the near plane (`faces.py`), so projected GT boxes line
up with their pixels. The mask holds agent index + 1, -(building index + 1) and 0 for ground / sky.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from rctad.geometry import make_transform, invert_transform, yaw_to_quat
from rctad.synth import exact
from rctad.synth.agents import Scene
from rctad.synth.classes import band_fractions
from rctad.synth.exact import POS, snap, snap_float
from rctad.synth.faces import Solid, closest_distance, visible_faces
from rctad.synth.rig import Camera, cameras
from rctad.synth.texture import TERRAIN, GroundTexture
from rctad.synth.world import World

_SHIFT = 3
_BUILDING_WALLS = ((196, 182, 160), (150, 150, 155), (160, 90, 70), (120, 150, 175))
MAX_GROUND = 1200.0


def ego_to_global(pose) -> np.ndarray:
    x, y, yaw = pose
    return make_transform(yaw_to_quat(float(yaw)), [float(x), float(y), 0.0])


_GEOMETRY: dict = {}


def _camera_geometry(cam: Camera) -> tuple:
    """Ground hit points ego x, y (H, W) float32, ray length t (H, W) (0: sky) and sky elevation (H, W), in
    float64 from snapped camera parameters with + - * / sqrt only (exact.py: the same on any CPU)."""
    key = (cam.channel, cam.hw, cam.translation, cam.rotation)
    if key not in _GEOMETRY:
        h, w = cam.hw
        u, v = np.meshgrid(np.arange(w, dtype=np.float64) + 0.5, np.arange(h, dtype=np.float64) + 0.5)
        m = snap(cam.cam_to_ego[:3, :3] @ np.linalg.inv(cam.intrinsic))
        tx, ty, tz = (float(c) for c in snap(cam.translation))
        rays = exact.rotate(m, np.stack([u, v, np.ones_like(u)], -1))                  # (H, W, 3)
        rays /= np.sqrt((rays[..., 0] * rays[..., 0] + rays[..., 1] * rays[..., 1]) + rays[..., 2] * rays[..., 2])[..., None]
        hit = rays[..., 2] < -1e-4
        t = np.where(hit, tz / np.maximum(-rays[..., 2], 1e-4), 0.0)
        t = np.where(t < MAX_GROUND, t, 0.0)
        elev = snap(np.clip(np.arcsin(np.clip(rays[..., 2], -1, 1)) / 0.6, 0.0, 1.0), 2.0 ** -12)
        _GEOMETRY.clear() if len(_GEOMETRY) > 12 else None
        gx, gy = ((c + t * rays[..., i]).astype(np.float32) for i, c in ((0, tx), (1, ty)))
        _GEOMETRY[key] = (gx, gy, t, elev)
    return _GEOMETRY[key]


class CameraView:
    """Per camera and scene: ground hit points, haze weights and the sky image."""

    def __init__(self, cam: Camera, light: dict):
        self.gx, self.gy, t, elev = _camera_geometry(cam)
        fog = float(snap(light["fog"]))
        haze = snap(np.where(t > 0, 1.0 - np.exp(-t / fog), 1.0), 2.0 ** -12)   # whole 4096ths
        top, bottom = snap(np.array(light["sky_top"], float)), snap(np.array(light["sky_bottom"], float))
        self.sky = np.clip(np.rint(bottom + (top - bottom) * elev[..., None]), 0, 255).astype(np.uint8)  # (H, W, 3)
        self.cam = cam
        rows_ground = np.nonzero((t > 0).any(axis=1))[0]
        rows_haze = np.nonzero((haze > 0.01).any(axis=1))[0]
        self.r0 = int(rows_ground[0]) if len(rows_ground) else cam.hw[0]    # first row that sees ground
        self.r1 = int(rows_haze[-1]) + 1 if len(rows_haze) else 0          # rows below need no haze
        r0, r1 = self.r0, max(self.r1, self.r0)
        self.w_ground = exact.weights(1.0 - haze[r0:r1])                   # (r1 - r0, W, 3) in 4096ths
        self.sky_base = exact.blend_base(self.sky[r0:r1], self.w_ground)


def lighting_gain(light: dict, normal: np.ndarray) -> np.ndarray:
    """Lambert shading of a surface with `normal` under the scene light -> (3,) RGB gain."""
    lam = max(0.0, float(np.dot(normal, light["sun"])))
    return light["exposure"] * np.asarray(light["tint"]) * (light["ambient"] + light["diffuse"] * lam)


def building_solids(world: World) -> list[Solid]:
    out = []
    for i, b in enumerate(world.buildings):
        floors = min(7, max(2, int(b.height / 3.2)))
        fr, cols = [0.35 / floors], [_BUILDING_WALLS[b.style]]
        wall = _BUILDING_WALLS[b.style]
        for f in range(floors):
            fr += [(f + 0.8) / floors, min(1.0, (f + 1.35) / floors)]
            cols += [(55, 65, 80), wall]
        out.append(Solid(snap([b.center[0], b.center[1], b.height / 2], POS), (b.wl[0], b.wl[1], b.height),
                         b.yaw, tuple(fr), tuple(cols), tuple(0.8 * np.array(wall)), -(i + 1)))
    return out


def agent_solids(scene: Scene, k: int) -> list[Solid]:
    """The drawn (and lidar-hit) box of every agent at key frame k: its annotation box, or its `body`
    (a bicycle rack's rail inside the rack area)."""
    out = []
    for i, a in enumerate(scene.agents):
        x, y, yaw = a.poses[k]
        wlh = a.wlh
        if a.body is not None:
            lateral, *wlh = a.body
            x, y = x - lateral * np.sin(yaw), y + lateral * np.cos(yaw)
            wlh = tuple(wlh)
        out.append(Solid(snap([x, y, wlh[2] / 2], POS), wlh, float(yaw), band_fractions(a.cls),
                         a.colours, a.top, i + 1))
    return out


def in_frustum(solids: list[Solid], g2c: np.ndarray, cam: Camera, max_dist: float = 300.0) -> np.ndarray:
    """(N,) bool: the bounding sphere of each solid meets the camera's view frustum."""
    c = np.array([s.center for s in solids]) @ g2c[:3, :3].T + g2c[:3, 3]     # (N, 3) camera frame
    r = np.array([0.5 * np.linalg.norm(s.wlh) for s in solids])
    k, (h, w) = cam.intrinsic, cam.hw
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    planes = np.array([[fx, 0, cx], [-fx, 0, w - cx], [0, fy, cy], [0, -fy, h - cy]], float)
    planes /= np.linalg.norm(planes, axis=1, keepdims=True)
    d = c @ planes.T                                                           # (N, 4)
    return (d >= -r[:, None]).all(axis=1) & (c[:, 2] > -r) & (c[:, 2] < max_dist)


class SceneRenderer:
    """Renders any camera at any key frame of one scene."""

    def __init__(self, scene: Scene, world: World, texture: GroundTexture, image_hw: tuple[int, int]):
        self.scene, self.texture = scene, texture
        self.light = scene.lighting
        self.views = [CameraView(c, self.light) for c in cameras(image_hw)]
        self.buildings = building_solids(world)
        g = lighting_gain(self.light, np.array([0.0, 0.0, 1.0]))
        ramp = np.arange(256, dtype=np.float64)[:, None] * g[None]
        self.ground_lut = np.clip(ramp, 0, 255).astype(np.uint8)[None]               # (1, 256, 3)
        self.haze = np.array(self.light["sky_bottom"])

    def render(self, k: int, cam_index: int, areas: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(H, W, 3) uint8 RGB image and (H, W) int32 instance mask of camera `cam_index` at key frame k.

        areas: if given, filled with agent id -> unoccluded projected area (px, clipped to the image).
        """
        view = self.views[cam_index]
        cam = view.cam
        e2g = ego_to_global(self.scene.ego[k])
        img = self._ground(view, e2g)
        mask = np.zeros(cam.hw, np.int32)
        c2g = e2g @ cam.cam_to_ego
        g2c = invert_transform(c2g)
        g2c[:3, :3], g2c[:3, 3] = snap(g2c[:3, :3]), snap(g2c[:3, 3], POS)      # exact.py: the same on any CPU
        cam_pos = snap(c2g[:3, 3], POS)
        solids = self.buildings + agent_solids(self.scene, k)
        near = [solids[i] for i in np.nonzero(in_frustum(solids, g2c, cam))[0]]
        near.sort(key=lambda s: -closest_distance(s, cam_pos[:2]))
        for s in near:
            area = self._draw(img, mask, s, cam, cam_pos, g2c, areas is not None and s.ident > 0)
            if area:
                areas[s.ident] = area
        return img, mask

    def _ground(self, view: CameraView, e2g: np.ndarray) -> np.ndarray:
        """Sky above row r0, textured ground below it, haze blended over rows above r1."""
        c, s = float(snap(e2g[0, 0])), float(snap(e2g[1, 0]))
        x, y = float(snap(e2g[0, 3], POS)), float(snap(e2g[1, 3], POS))
        p, top = self.texture.ppm, self.texture.extent[1]
        m = ((p * c, -(p * s), p * x), (-(p * s), -(p * c), p * (top - y)))    # ego xy -> texture (col, row)
        img = view.sky.copy()
        r0, r1 = view.r0, max(view.r1, view.r0)
        if r0 >= img.shape[0]:
            return img
        xy, frac = exact.remap_maps(m, view.gx[r0:], view.gy[r0:])
        g = cv2.remap(self.texture.image, xy, frac, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                      borderValue=TERRAIN)
        g = cv2.LUT(g, self.ground_lut)
        if r1 > r0:
            g[: r1 - r0] = exact.blend(g[: r1 - r0], view.w_ground, view.sky_base)
        img[r0:] = g
        return img

    def _draw(self, img, mask, solid: Solid, cam: Camera, cam_pos, g2c, want_area: bool = False) -> float:
        """Paint one solid; with want_area, return its projected hull area inside the image."""
        wholes = []
        dist = closest_distance(solid, cam_pos[:2])
        haze = snap_float(1.0 - math.exp(-dist / self.light["fog"]))
        for nrm, whole, bands in visible_faces(solid, cam_pos, g2c, cam.intrinsic, cam.hw):
            if len(whole) < 3:
                continue
            gain = [float(g) for g in lighting_gain(self.light, nrm) * (1 - haze)]
            fog = [float(h) * haze for h in self.haze]
            for uv, colour in bands:
                if len(uv) >= 3:
                    col = tuple(snap_float(min(c * g + f, 255.0), 2.0 ** -12) for c, g, f in zip(colour, gain, fog))
                    cv2.fillPoly(img, [np.round(uv * (1 << _SHIFT)).astype(np.int32)], col, cv2.LINE_AA, _SHIFT)
            cv2.fillPoly(mask, [np.round(whole * (1 << _SHIFT)).astype(np.int32)], int(solid.ident),
                         cv2.LINE_8, _SHIFT)
            wholes.append(whole)
        if not want_area or not wholes:
            return 0.0
        hull = cv2.convexHull(np.concatenate(wholes).astype(np.float32))
        h, w = cam.hw
        rect = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float32)
        area, _ = cv2.intersectConvexConvex(rect, hull)
        return max(float(area), 0.0)


def render_camera(scene: Scene, world: World, texture: GroundTexture, k: int, channel: str,
                  image_hw: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """One camera of one key frame: (H, W, 3) uint8 RGB and (H, W) int32 mask (agent index + 1)."""
    from rctad.config import CAMERAS
    return SceneRenderer(scene, world, texture, image_hw).render(k, CAMERAS.index(channel))
