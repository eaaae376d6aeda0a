"""A location's map in the nuScenes map-expansion format (v1.3) and its semantic-prior PNG.

All 19 keys are written. Geometry records: node {token, x, y}; line {token, node_tokens}; polygon
{token, exterior_node_tokens, holes}. Layers: drivable_area (one record, every road strip and
intersection box), road_segment (strips and boxes, `is_intersection`), road_block (one per road
side), lane and lane_connector (polygons around the lane centre lines), ped_crossing, walkway,
road_divider (centre lines), lane_divider (between the two lanes of a side), connectivity (lane
graph); stop_line, carpark_area, traffic_light are empty and arcline_path_3 is {}.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np

from rctad.synth.paths import Path2D, strip_polygon
from rctad.synth.texture import drivable_mask
from rctad.synth.world import HALF_ROAD, LANE_W, World

MAP_VERSION = "1.3"


class _Records:
    def __init__(self, prefix: str):
        self.prefix = prefix
        self.layers = {k: [] for k in ("node", "line", "polygon", "drivable_area", "road_segment", "road_block",
                                       "lane", "ped_crossing", "walkway", "stop_line", "carpark_area",
                                       "road_divider", "lane_divider", "traffic_light", "lane_connector")}
        self.count = 0

    def token(self, kind: str) -> str:
        self.count += 1
        return hashlib.md5(f"{self.prefix}/{kind}/{self.count}".encode()).hexdigest()

    def nodes(self, pts: np.ndarray) -> list[str]:
        toks = []
        for x, y in np.asarray(pts, float):
            t = self.token("node")
            self.layers["node"].append({"token": t, "x": round(float(x), 3), "y": round(float(y), 3)})
            toks.append(t)
        return toks

    def polygon(self, pts: np.ndarray) -> str:
        t = self.token("polygon")
        self.layers["polygon"].append({"token": t, "exterior_node_tokens": self.nodes(_simplify(pts, True)),
                                       "holes": []})
        return t

    def line(self, pts: np.ndarray) -> tuple[str, list[str]]:
        t = self.token("line")
        nodes = self.nodes(_simplify(pts, False))
        self.layers["line"].append({"token": t, "node_tokens": nodes})
        return t, nodes

    def add(self, layer: str, **fields) -> str:
        t = self.token(layer)
        self.layers[layer].append({"token": t, **fields})
        return t


def _simplify(pts: np.ndarray, closed: bool) -> np.ndarray:
    """Drop collinear vertices (tolerance 2 cm) so straight roads keep only their ends."""
    p = np.asarray(pts, np.float32).reshape(-1, 1, 2)
    out = cv2.approxPolyDP(p, 0.02, closed).reshape(-1, 2).astype(np.float64)
    return out if len(out) >= (3 if closed else 2) else np.asarray(pts, float)


def _edge(rec: _Records, path: Path2D, at_end: bool, half: float) -> str:
    s = path.length if at_end else 0.0
    c = path.xy([s])[0]
    yaw = float(path.yaw([s])[0])
    n = np.array([-np.sin(yaw), np.cos(yaw)])
    return rec.line(np.array([c - half * n, c + half * n]))[0]


def expansion(world: World, seed: int) -> dict:
    """The map-expansion JSON object of one world."""
    rec = _Records(f"{world.location}/{seed}")
    da = rec.token("drivable_area")
    da_polys = []
    road_segments = []
    for road in world.roads:
        poly = rec.polygon(strip_polygon(road.path, HALF_ROAD, -HALF_ROAD))
        da_polys.append(poly)
        seg = rec.add("road_segment", polygon_token=poly, is_intersection=False, drivable_area_token=da)
        road_segments.append(seg)
        for side in (1, -1):
            half = strip_polygon(road.path, HALF_ROAD, 0.0) if side > 0 else strip_polygon(road.path, 0.0, -HALF_ROAD)
            base = road.path if side < 0 else road.path.reversed()
            rec.add("road_block", polygon_token=rec.polygon(half), road_segment_token=seg,
                    from_edge_line_token=_edge(rec, base, False, HALF_ROAD / 2),
                    to_edge_line_token=_edge(rec, base, True, HALF_ROAD / 2))
            lt, nodes = rec.line(road.path.offset(side * LANE_W).pts)
            rec.add("lane_divider", line_token=lt,
                    lane_divider_segments=[{"node_token": n, "segment_type": "DOUBLE_DASHED_WHITE"} for n in nodes])
        rec.add("road_divider", line_token=rec.line(road.path.pts)[0], road_segment_token=seg)
    node_segment = {}
    for node, box in zip(world.nodes, world.intersection_boxes()):
        poly = rec.polygon(box)
        da_polys.append(poly)
        node_segment[node.id] = rec.add("road_segment", polygon_token=poly, is_intersection=True,
                                        drivable_area_token=da)
    rec.layers["drivable_area"].append({"token": da, "polygon_tokens": da_polys})
    lane_tokens = _lanes(rec, world)
    for c in world.crossings():
        rec.add("ped_crossing", polygon_token=rec.polygon(c["polygon"]), road_segment_token=node_segment[c["node"]])
    for poly in world.walkway_polygons():
        rec.add("walkway", polygon_token=rec.polygon(poly))
    out = dict(rec.layers)
    out["arcline_path_3"] = {}
    out["connectivity"] = _connectivity(world, lane_tokens)
    out["version"] = MAP_VERSION
    out["canvas_edge"] = [float(world.extent[0]), float(world.extent[1])]
    return out


def _lanes(rec: _Records, world: World) -> tuple[list[str], list[str]]:
    lanes = []
    for lane in world.lanes:
        left = rec.nodes(_simplify(lane.path.offset(LANE_W / 2).pts, False))
        right = rec.nodes(_simplify(lane.path.offset(-LANE_W / 2).pts, False))
        left_type = "DOUBLE_SOLID_YELLOW" if lane.k == 0 else "DOUBLE_DASHED_WHITE"
        right_type = "DOUBLE_DASHED_WHITE" if lane.k == 0 else "SINGLE_SOLID_WHITE"
        lanes.append(rec.add(
            "lane", polygon_token=rec.polygon(strip_polygon(lane.path, LANE_W / 2, -LANE_W / 2)), lane_type="CAR",
            from_edge_line_token=_edge(rec, lane.path, False, LANE_W / 2),
            to_edge_line_token=_edge(rec, lane.path, True, LANE_W / 2),
            left_lane_divider_segments=[{"node_token": n, "segment_type": left_type} for n in left],
            right_lane_divider_segments=[{"node_token": n, "segment_type": right_type} for n in right]))
    conns = [rec.add("lane_connector", polygon_token=rec.polygon(strip_polygon(c.path, LANE_W / 2, -LANE_W / 2)))
             for c in world.connectors]
    return lanes, conns


def _connectivity(world: World, tokens: tuple[list[str], list[str]]) -> dict:
    lanes, conns = tokens
    graph = {t: {"incoming": [], "outgoing": []} for t in lanes + conns}
    for ci, c in enumerate(world.connectors):
        graph[conns[ci]]["incoming"].append(lanes[c.lane_in])
        graph[conns[ci]]["outgoing"].append(lanes[c.lane_out])
        graph[lanes[c.lane_in]]["outgoing"].append(conns[ci])
        graph[lanes[c.lane_out]]["incoming"].append(conns[ci])
    return graph


def prior_filename(location: str, seed: int) -> str:
    """`maps/<hash>.png`, the path that the `map` table's `filename` holds."""
    return f"maps/{hashlib.md5(f'semantic_prior/{location}/{seed}'.encode()).hexdigest()}.png"


def write_maps(root: Path, worlds: list[World], seed: int) -> None:
    """maps/expansion/<location>.json and the semantic-prior PNG of every world."""
    (root / "maps" / "expansion").mkdir(parents=True, exist_ok=True)
    for world in worlds:
        expansion_json, prior_png = _map_files(world, seed)
        (root / "maps" / "expansion" / f"{world.location}.json").write_text(expansion_json)
        (root / prior_filename(world.location, seed)).write_bytes(prior_png)


_MAP_FILES: dict = {}


def _map_files(world: World, seed: int) -> tuple[str, bytes]:
    """(expansion JSON, semantic-prior PNG) of a world, deterministic in (location, seed) as the world
    is: a process that writes several sets (the tests) encodes each location's maps once. json.dumps,
    not json.dump: the same bytes from CPython's C encoder (dump to a file runs the pure-Python one)."""
    key = (world.location, seed)
    if key not in _MAP_FILES:
        while len(_MAP_FILES) >= 8:                # about 1.4 MB each: two seeds' four locations
            _MAP_FILES.pop(next(iter(_MAP_FILES)))
        ok, png = cv2.imencode(".png", drivable_mask(world), [cv2.IMWRITE_PNG_COMPRESSION, 1])
        assert ok, "OpenCV could not encode a PNG"
        _MAP_FILES[key] = (json.dumps(expansion(world, seed), separators=(",", ":")), png.tobytes())
    return _MAP_FILES[key]
