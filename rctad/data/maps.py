"""Map geometry around the ego from the devkit's `NuScenesMap`, in the ego frame.

`MapIndex` extracts the shapely geometry of the layers we use once per location (the devkit's
`extract_polygon` / `extract_line`) and puts it in an STRtree: the devkit's
`get_records_in_patch` re-extracts every record of a layer per call, which is far too slow for
the 34k samples of trainval; the tree gives the same records (bounding-box intersection).

Vector map classes (MAP_CLASSES, the MapTR / VAD / SparseDrive convention): `ped_crossing`
(contours of the crossing polygons), `divider` (lane_divider + road_divider lines), `boundary`
(contour of the union of road_segment and lane polygons); each clipped to the ego patch
|x| <= range_x (longitudinal), |y| <= range_y (lateral) and resampled to P equidistant points.
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from rctad.errors import UserError

POLYGON_LAYERS = ("drivable_area", "road_segment", "lane", "ped_crossing", "walkway", "lane_connector")
LINE_LAYERS = ("lane_divider", "road_divider")
CLIP_MARGIN_M = 2.0  # polygons are clipped to the patch plus this margin before their contours are taken


class MapIndex:
    """Shapely geometry per layer of one location, with an STRtree each."""

    def __init__(self, dataroot: str | Path, location: str):
        import shapely
        from nuscenes.map_expansion.map_api import NuScenesMap
        path = Path(dataroot) / "maps" / "expansion" / f"{location}.json"
        if not path.is_file():
            raise UserError(f"map expansion '{path}' is missing; extract the nuScenes map expansion (v1.3) "
                            f"under <dataroot>/maps/expansion")
        try:
            nmap = NuScenesMap(dataroot=str(dataroot), map_name=location)
        except Exception as err:  # the devkit raises bare Exception / AssertionError / KeyError
            raise UserError(f"map expansion '{path}' could not be read ({err}); re-extract it") from None
        self.geoms: dict[str, list] = {}
        for layer in POLYGON_LAYERS:
            polys = []
            for rec in getattr(nmap, layer):
                tokens = rec["polygon_tokens"] if layer == "drivable_area" else [rec["polygon_token"]]
                polys += [_valid(nmap.extract_polygon(t)) for t in tokens]
            self.geoms[layer] = [p for p in polys if not p.is_empty]
        # road segments flagged as intersections (the pdm-open protocol's TTC rule)
        self.geoms["intersection"] = [p for p in (_valid(nmap.extract_polygon(r["polygon_token"]))
                                                  for r in nmap.road_segment if r.get("is_intersection")) if not p.is_empty]
        for layer in LINE_LAYERS:
            self.geoms[layer] = [nmap.extract_line(rec["line_token"]) for rec in getattr(nmap, layer)]
        self.trees = {k: shapely.STRtree(v) for k, v in self.geoms.items()}

    def query(self, layer: str, region) -> list:
        """Geometries of a layer whose bounding boxes meet `region` (global frame), in index order."""
        idx = np.sort(self.trees[layer].query(region))
        return [self.geoms[layer][i] for i in idx]


def _valid(poly):
    import shapely
    return poly if poly.is_valid else shapely.make_valid(poly)


@lru_cache(maxsize=8)
def map_index(dataroot: str, location: str) -> MapIndex:
    return MapIndex(dataroot, location)


def global_to_ego_2d(ego_pose: np.ndarray):
    """Shapely transform global -> ego for map geometry (yaw and translation only: maps are 2D)."""
    import shapely
    yaw = np.arctan2(ego_pose[1, 0], ego_pose[0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, s], [-s, c]])  # R(yaw)^T
    t = ego_pose[:2, 3]

    def apply(geom):
        return shapely.transform(geom, lambda xy: (xy - t) @ rot.T)
    return apply


def ego_region(ego_pose: np.ndarray, half_x: float, half_y: float):
    """The global-frame polygon of the ego rectangle |x| <= half_x, |y| <= half_y."""
    from shapely.geometry import Polygon
    corners = np.array([[half_x, half_y], [-half_x, half_y], [-half_x, -half_y], [half_x, -half_y]])
    yaw = np.arctan2(ego_pose[1, 0], ego_pose[0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    return Polygon(corners @ np.array([[c, s], [-s, c]]) + ego_pose[:2, 3])


def local_geometry(index: MapIndex, layer: str, ego_pose: np.ndarray, half_x: float, half_y: float) -> list:
    """Geometries of a layer near the ego, in the ego frame, clipped to the rectangle plus a margin."""
    from shapely.geometry import box
    region = ego_region(ego_pose, half_x + CLIP_MARGIN_M, half_y + CLIP_MARGIN_M)
    to_ego = global_to_ego_2d(ego_pose)
    clip = box(-half_x - CLIP_MARGIN_M, -half_y - CLIP_MARGIN_M, half_x + CLIP_MARGIN_M, half_y + CLIP_MARGIN_M)
    out = []
    for geom in index.query(layer, region):
        local = to_ego(geom).intersection(clip)
        if not local.is_empty:
            out.append(local)
    return out


def _line_parts(geom) -> list:
    """LineStrings of any geometry (points and empty parts dropped), contiguous pieces merged."""
    from shapely.geometry import LineString, MultiLineString
    from shapely.ops import linemerge
    parts = []
    stack = [geom]
    while stack:
        g = stack.pop()
        if isinstance(g, LineString):
            if g.length > 0:
                parts.append(g)
        elif hasattr(g, "geoms"):
            stack.extend(reversed(list(g.geoms)))
    if len(parts) > 1:
        merged = linemerge(MultiLineString(parts))
        parts = list(merged.geoms) if hasattr(merged, "geoms") else [merged]
    return parts


def resample(line, points: int) -> np.ndarray:
    """(points, 2) equidistant points along a LineString, both ends included."""
    import shapely
    dist = np.linspace(0.0, line.length, points)
    return shapely.get_coordinates(shapely.line_interpolate_point(line, dist))


def contours(polygons: list) -> list:
    """Exterior and interior rings of the union of polygons, as LineStrings."""
    from shapely.ops import unary_union
    if not polygons:
        return []
    union = unary_union(polygons)
    return _line_parts(union.boundary)


def vector_polylines(index: MapIndex, ego_pose: np.ndarray, range_xy: tuple[float, float],
                     points: int) -> dict[str, list[np.ndarray]]:
    """MAP_CLASSES -> list of (points, 2) ego-frame polylines inside the patch (module docstring)."""
    from shapely.geometry import box
    hx, hy = range_xy
    patch = box(-hx, -hy, hx, hy)
    lines = {
        "ped_crossing": contours(local_geometry(index, "ped_crossing", ego_pose, hx, hy)),
        "divider": [g for layer in LINE_LAYERS for g in local_geometry(index, layer, ego_pose, hx, hy)],
        "boundary": contours(local_geometry(index, "road_segment", ego_pose, hx, hy)
                             + local_geometry(index, "lane", ego_pose, hx, hy)),
    }
    out = {}
    for cls, geoms in lines.items():
        pieces = [p for g in geoms for p in _line_parts(g.intersection(patch))]
        out[cls] = [resample(p, points) for p in pieces if p.length > 1e-3]
    return out
