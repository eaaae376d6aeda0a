"""BEV semantic masks (SEG_CLASSES) on a `BevGrid`, rasterised with OpenCV from ego-frame geometry.

Map classes come from the map expansion polygons / lines (drivable_area, ped_crossing, walkway;
divider = lane_divider + road_divider drawn one cell wide), box classes from GT box footprints
(vehicle = the seven vehicle detection classes, pedestrian). An area cell is set when its centre
(row i at x(i), column j at y(j), geometry.py) lies inside the geometry, so masks index exactly like
every other BEV tensor of the toolkit and areas are unbiased; dividers mark the cells a line crosses
(OpenCV, one cell wide) and every box also marks the cell of its centre.
"""
from __future__ import annotations

import cv2
import numpy as np

from rctad.config import DETECTION_CLASSES, SEG_CLASSES
from rctad.data.maps import LINE_LAYERS, MapIndex, local_geometry
from rctad.data.records import Boxes
from rctad.geometry import BevGrid

VEHICLE_CLASSES = ("car", "truck", "construction_vehicle", "bus", "trailer", "motorcycle", "bicycle")
PEDESTRIAN_CLASSES = ("pedestrian",)
_SHIFT = 4  # fixed-point bits for sub-cell vertex positions


def _cv_points(xy: np.ndarray, grid: BevGrid) -> np.ndarray:
    """Ego (N, 2) -> OpenCV fixed-point (N, 2) int32 (x = column, y = row; cell centres on integers)."""
    rc = grid.to_cell(xy) - 0.5                      # (N, 2) row, col with centres at integers
    return np.round(rc[:, ::-1] * (1 << _SHIFT)).astype(np.int32)


def _polygons_of(geom) -> list:
    if geom.geom_type == "Polygon":
        return [geom]
    return [p for g in getattr(geom, "geoms", []) for p in _polygons_of(g)]


def fill_polygons(geoms: list, grid: BevGrid) -> np.ndarray:
    """(H, W) bool: cells whose centres lie inside any polygon (holes respected; shapely, exact)."""
    import shapely
    centers = grid.cell_centers()                                   # (H, W, 2)
    out = np.zeros(grid.hw, dtype=bool)
    for geom in geoms:
        for poly in _polygons_of(geom):
            x0, y0, x1, y1 = poly.bounds
            rows = np.flatnonzero((centers[:, 0, 0] >= x0) & (centers[:, 0, 0] <= x1))
            cols = np.flatnonzero((centers[0, :, 1] >= y0) & (centers[0, :, 1] <= y1))
            if rows.size == 0 or cols.size == 0:
                continue
            sub = centers[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]  # (h, w, 2)
            shapely.prepare(poly)
            out[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1] |= shapely.contains_xy(poly, sub[..., 0], sub[..., 1])
    return out


def draw_lines(geoms: list, grid: BevGrid) -> np.ndarray:
    """(H, W) bool: cells crossed by any line, one cell wide."""
    out = np.zeros(grid.hw, dtype=np.uint8)
    for geom in geoms:
        stack = [geom]
        while stack:
            g = stack.pop()
            if g.geom_type == "LineString" and len(g.coords) > 1:
                pts = _cv_points(np.asarray(g.coords)[:, :2], grid)
                cv2.polylines(out, [pts], False, 1, thickness=1, lineType=cv2.LINE_8, shift=_SHIFT)
            elif hasattr(g, "geoms"):
                stack.extend(g.geoms)
    return out.astype(bool)


def box_mask(boxes: Boxes, classes: tuple[str, ...], grid: BevGrid) -> np.ndarray:
    """(H, W) bool: cells whose centres lie in the footprint of a box of the given classes, plus the
    cell holding each box centre (so a pedestrian smaller than a cell is not lost)."""
    centers = grid.cell_centers()                                   # (H, W, 2)
    out = np.zeros(grid.hw, dtype=bool)
    wanted = [DETECTION_CLASSES.index(c) for c in classes]
    for i in np.flatnonzero(np.isin(boxes.label, wanted)):
        c, s = np.cos(boxes.yaw[i]), np.sin(boxes.yaw[i])
        d = centers - boxes.center[i, :2]                           # (H, W, 2)
        along, across = d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c
        w, l = boxes.wlh[i, 0], boxes.wlh[i, 1]
        out |= (np.abs(along) <= l / 2) & (np.abs(across) <= w / 2)
        if grid.contains(boxes.center[i:i + 1, :2])[0]:
            r, col = grid.to_cell(boxes.center[i:i + 1, :2])[0].astype(int)
            out[r, col] = True
    return out


def semantic_masks(index: MapIndex, ego_pose: np.ndarray, boxes: Boxes, grid: BevGrid) -> np.ndarray:
    """(len(SEG_CLASSES), H, W) bool masks of one sample in its ego frame."""
    r = grid.range

    def near(layer):
        return local_geometry(index, layer, ego_pose, r, r)

    layers = {
        "drivable_area": fill_polygons(near("drivable_area"), grid),
        "ped_crossing": fill_polygons(near("ped_crossing"), grid),
        "walkway": fill_polygons(near("walkway"), grid),
        "divider": draw_lines([g for layer in LINE_LAYERS for g in near(layer)], grid),
        "vehicle": box_mask(boxes, VEHICLE_CLASSES, grid),
        "pedestrian": box_mask(boxes, PEDESTRIAN_CLASSES, grid),
    }
    return np.stack([layers[c] for c in SEG_CLASSES])
