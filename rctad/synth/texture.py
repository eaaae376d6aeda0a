"""The ground of a location as a top-down RGB raster: terrain, walkways, asphalt and road markings.

Raster convention (as the nuScenes semantic prior): `ppm` pixels per metre, origin at the
bottom-left, so global (x, y) lands on column x * ppm and row (height - y) * ppm. Markings: solid
white edge lines between lanes and parking strips, double yellow road dividers, dashed white lane
dividers, zebra crossings and stop lines.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rctad.synth.exact import gaussian_blur3
from rctad.synth.paths import Path2D, strip_polygon
from rctad.synth.world import CROSS_W, HALF_ROAD, LANE_W, World, location_seed

PPM = 10.0
_SHIFT = 4
ASPHALT = (72, 74, 78)
WALKWAY = (168, 165, 158)
TERRAIN = (92, 108, 70)
WHITE = (235, 235, 230)
YELLOW = (225, 185, 40)


@dataclass
class GroundTexture:
    image: np.ndarray           # (H, W, 3) uint8 RGB
    ppm: float
    extent: tuple               # (width, height) m

    def pixel_affine(self) -> np.ndarray:
        """2x3 matrix: global (x, y, 1) -> (column, row)."""
        return np.array([[self.ppm, 0.0, 0.0], [0.0, -self.ppm, self.extent[1] * self.ppm]])


def _px(world: World, pts: np.ndarray, ppm: float) -> np.ndarray:
    p = np.asarray(pts, float)
    q = np.stack([p[:, 0] * ppm, (world.extent[1] - p[:, 1]) * ppm], axis=1)
    return np.round(q * (1 << _SHIFT)).astype(np.int32)


def _fill(img, world, polys, colour, ppm):
    cv2.fillPoly(img, [_px(world, p, ppm) for p in polys], colour, cv2.LINE_AA, _SHIFT)


def _line(img, world, pts, colour, width_m, ppm):
    t = max(1, int(round(width_m * ppm)))
    cv2.polylines(img, [_px(world, pts, ppm)], False, colour, t, cv2.LINE_AA, _SHIFT)


def _dashed(path: Path2D, dash: float = 3.0, gap: float = 5.0) -> list[np.ndarray]:
    out, s = [], 1.0
    while s + dash < path.length:
        out.append(path.xy(np.linspace(s, s + dash, 4)))
        s += dash + gap
    return out


def drivable_polygons(world: World) -> list[np.ndarray]:
    return [strip_polygon(r.path, HALF_ROAD, -HALF_ROAD) for r in world.roads] + world.intersection_boxes()


def draw_markings(img: np.ndarray, world: World, ppm: float) -> None:
    for road in world.roads:
        for side in (1, -1):
            _line(img, world, road.path.offset(side * 2 * LANE_W).pts, WHITE, 0.15, ppm)
            _line(img, world, road.path.offset(side * 0.15).pts, YELLOW, 0.12, ppm)
            for dash in _dashed(road.path.offset(side * LANE_W)):
                _line(img, world, dash, WHITE, 0.15, ppm)
    for c in world.crossings():
        d, n = c["dir"], np.array([-c["dir"][1], c["dir"][0]])
        for off in np.arange(-HALF_ROAD + 0.5, HALF_ROAD - 0.4, 1.0):
            q = c["center"] + n * off
            stripe = np.array([q + d * a * (CROSS_W / 2 - 0.2) + n * b * 0.25 for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
            _fill(img, world, [stripe], WHITE, ppm)
        # stop line on the incoming half (driving on the right: the right of the incoming heading)
        stop_c = c["center"] + d * (CROSS_W / 2 + 0.6)
        _line(img, world, np.array([stop_c + n * 0.3, stop_c + n * 2 * LANE_W]), WHITE, 0.4, ppm)


def build_texture(world: World, seed: int = 0, ppm: float = PPM) -> GroundTexture:
    rng = np.random.default_rng(location_seed(world.location, seed) + 1)
    w, h = int(round(world.extent[0] * ppm)), int(round(world.extent[1] * ppm))
    low = rng.uniform(0.8, 1.15, (h // 64 + 2, w // 64 + 2, 1)) * np.asarray(TERRAIN, float)
    img = cv2.resize(np.clip(low, 0, 255).astype(np.uint8), (w, h), interpolation=cv2.INTER_LINEAR_EXACT)
    _fill(img, world, world.walkway_polygons(), WALKWAY, ppm)
    _fill(img, world, drivable_polygons(world), ASPHALT, ppm)
    draw_markings(img, world, ppm)
    grain = gaussian_blur3(rng.uniform(0, 12, (256, 256)).astype(np.float32), 0.8)   # not cv2's SIMD float path
    grain = np.repeat(np.round(grain).astype(np.uint8)[..., None], 3, axis=2)
    img = cv2.add(img, np.tile(grain, (h // 256 + 1, w // 256 + 1, 1))[:h, :w])
    img = cv2.subtract(img, (6.0, 6.0, 6.0, 0.0))
    return GroundTexture(img, ppm, world.extent)


def drivable_mask(world: World, ppm: float = PPM) -> np.ndarray:
    """(H, W) uint8 semantic prior: 255 on the drivable area, origin bottom-left (row 0 = max y)."""
    w, h = int(round(world.extent[0] * ppm)), int(round(world.extent[1] * ppm))
    mask = np.zeros((h, w), np.uint8)
    cv2.fillPoly(mask, [_px(world, p, ppm) for p in drivable_polygons(world)], 255, cv2.LINE_8, _SHIFT)
    return mask
