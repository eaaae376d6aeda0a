"""The static world of one map location: a road network with lanes, intersections and curves.

Layout: an n x m lattice of nodes joined by straight two-way roads; the outer ring of the lattice is
one road with rounded corners (the curves), so its interior nodes are T-junctions and the inner
nodes are 4-way intersections. Every road has, on each side of its centre line: two driving lanes
(inner, outer; 3.5 m each), a parking strip (2.5 m) and a walkway (3 m) beyond the kerb. Driving is
on the right in every location (a simplification: Singapore drives on the left). Intersections carry
a zebra crossing on every arm and connectors for straight, left (inner lane) and right (outer lane)
movements. Blocks are filled with buildings (unannotated, for occlusion and context).

The network is built in a local frame and placed in the global frame by a per-location rotation and
offset, so roads are not axis-aligned. Arms of a node: 0 = east, 1 = north, 2 = west, 3 = south
(local frame, rotated with the world).
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from rctad.synth.paths import Path2D, arc, bezier_connector, concat, straight

LANE_W = 3.5
PARK_W = 2.5
HALF_ROAD = 2 * LANE_W + PARK_W        # 9.5 m: centre line to kerb
WALK_W = 3.0
LANE_TRIM = 4.0                         # lanes stop this far before the intersection box
CROSS_W = 3.0                           # zebra crossing depth along the arm
RING_RADIUS = 30.0
LOCATIONS = ("singapore-onenorth", "singapore-hollandvillage", "singapore-queenstown", "boston-seaport")
_ARM_DIRS = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])


@dataclass
class Node:
    id: int
    xy: np.ndarray                      # (2,) global
    arms: set = field(default_factory=set)


@dataclass
class Road:
    path: Path2D                        # centre line, trimmed at the intersection boxes
    a: int                              # start node id
    b: int                              # end node id
    arm_a: int
    arm_b: int


@dataclass
class Lane:
    path: Path2D
    road: int
    forward: bool                       # along the road's direction
    k: int                              # 0 inner (next to the road divider), 1 outer
    from_node: int
    from_arm: int
    to_node: int
    to_arm: int


@dataclass
class Connector:
    path: Path2D
    node: int
    lane_in: int
    lane_out: int
    turn: str                           # "straight" | "left" | "right"


@dataclass
class Building:
    center: np.ndarray                  # (2,)
    wl: tuple[float, float]             # width (across yaw), length (along yaw)
    yaw: float
    height: float
    style: int


@dataclass
class World:
    location: str
    extent: tuple[float, float]         # canvas width, height (m); global x in [0, w], y in [0, h]
    rotation: float
    nodes: list[Node]
    roads: list[Road]
    lanes: list[Lane] = field(default_factory=list)
    connectors: list[Connector] = field(default_factory=list)
    successors: dict = field(default_factory=dict)  # lane index -> [connector index]
    buildings: list[Building] = field(default_factory=list)

    def arm_dir(self, arm: int) -> np.ndarray:
        c, s = np.cos(self.rotation), np.sin(self.rotation)
        d = _ARM_DIRS[arm % 4]
        return np.array([c * d[0] - s * d[1], s * d[0] + c * d[1]])

    def crossings(self) -> list[dict]:
        """Every zebra crossing: polygon (4, 2), walk line endpoints, node and arm."""
        out = []
        for node in self.nodes:
            for arm in sorted(node.arms):
                d = self.arm_dir(arm)
                n = np.array([-d[1], d[0]])
                c = node.xy + d * (HALF_ROAD + CROSS_W / 2)
                poly = np.array([c + d * sx * CROSS_W / 2 + n * sy * HALF_ROAD
                                 for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
                reach = HALF_ROAD + WALK_W / 2
                out.append({"polygon": poly, "p0": c - n * reach, "p1": c + n * reach,
                            "node": node.id, "arm": arm, "center": c, "dir": d})
        return out

    def intersection_boxes(self) -> list[np.ndarray]:
        boxes = []
        for node in self.nodes:
            d0, d1 = self.arm_dir(0), self.arm_dir(1)
            boxes.append(np.array([node.xy + HALF_ROAD * (sx * d0 + sy * d1)
                                   for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]))
        return boxes

    def walkway_polygons(self) -> list[np.ndarray]:
        """Kerb-side strips along every road plus the corner pieces around each intersection."""
        from rctad.synth.paths import strip_polygon
        polys = []
        for road in self.roads:
            polys.append(strip_polygon(road.path, HALF_ROAD + WALK_W, HALF_ROAD))
            polys.append(strip_polygon(road.path, -HALF_ROAD, -HALF_ROAD - WALK_W))
        a, b = HALF_ROAD, HALF_ROAD + WALK_W
        for node in self.nodes:
            d0, d1 = self.arm_dir(0), self.arm_dir(1)
            for q in range(4):
                u, v = self.arm_dir(q), self.arm_dir(q + 1)
                polys.append(np.array([node.xy + a * u + a * v, node.xy + b * u + a * v,
                                       node.xy + b * u + b * v, node.xy + a * u + b * v]))
            for arm in range(4):
                if arm not in node.arms:   # closed side of a T-junction: a walkway along the box
                    u, v = self.arm_dir(arm), self.arm_dir(arm + 1)
                    polys.append(np.array([node.xy + a * u - b * v, node.xy + b * u - b * v,
                                           node.xy + b * u + b * v, node.xy + a * u + b * v]))
            del d0, d1
        return polys

    def walk_paths(self) -> list[Path2D]:
        """Centre lines of the walkway strips (both sides of every road)."""
        mid = HALF_ROAD + WALK_W / 2
        return [p for road in self.roads for p in (road.path.offset(mid), road.path.offset(-mid).reversed())]


def location_seed(location: str, seed: int) -> int:
    return int(hashlib.md5(f"{location}/{seed}".encode()).hexdigest()[:8], 16)


def build_world(location: str, seed: int = 0) -> World:
    """The road network of one location (deterministic in location and seed)."""
    rng = np.random.default_rng(location_seed(location, seed))
    n, m = 4, 4
    sx, sy = rng.uniform(100, 120), rng.uniform(100, 120)
    rotation = float(rng.uniform(-0.4, 0.4))
    xs, ys = np.arange(n) * sx, np.arange(m) * sy
    margin = 60.0
    c, s = np.cos(rotation), np.sin(rotation)
    corners = np.array([[xs[0], ys[0]], [xs[-1], ys[0]], [xs[-1], ys[-1]], [xs[0], ys[-1]]])
    rot = corners @ np.array([[c, s], [-s, c]])
    shift = margin - rot.min(axis=0)
    extent = tuple(float(v) for v in np.ceil(rot.max(axis=0) - rot.min(axis=0) + 2 * margin))

    def to_global(p):
        p = np.atleast_2d(np.asarray(p, float))
        return p @ np.array([[c, s], [-s, c]]) + shift

    ids = {}
    nodes = []
    for i in range(n):
        for j in range(m):
            if (i in (0, n - 1)) and (j in (0, m - 1)):
                continue                     # ring corners are curves, not nodes
            ids[(i, j)] = len(nodes)
            nodes.append(Node(len(nodes), to_global([xs[i], ys[j]])[0]))
    world = World(location, extent, rotation, nodes, [])
    _add_ring(world, xs, ys, ids, to_global)
    _add_interior(world, xs, ys, ids, to_global, n, m)
    _build_lanes(world)
    _build_connectors(world)
    _add_buildings(world, xs, ys, to_global, rng)
    return world


def _arm_of(world: World, node: Node, p) -> int:
    d = np.asarray(p) - node.xy
    best = int(np.argmax([np.dot(d, world.arm_dir(a)) for a in range(4)]))
    return best


def _add_road(world: World, path: Path2D, a: int, b: int) -> None:
    na, nb = world.nodes[a], world.nodes[b]
    arm_a, arm_b = _arm_of(world, na, path.pts[0]), _arm_of(world, nb, path.pts[-1])
    na.arms.add(arm_a)
    nb.arms.add(arm_b)
    world.roads.append(Road(path, a, b, arm_a, arm_b))


def _ring_path(xs, ys) -> Path2D:
    r = RING_RADIUS
    x0, x1, y0, y1 = xs[0], xs[-1], ys[0], ys[-1]
    h = np.pi / 2
    return concat([
        straight([x0 + r, y0], [x1 - r, y0]), arc([x1 - r, y0 + r], r, -h, 0),
        straight([x1, y0 + r], [x1, y1 - r]), arc([x1 - r, y1 - r], r, 0, h),
        straight([x1 - r, y1], [x0 + r, y1]), arc([x0 + r, y1 - r], r, h, 2 * h),
        straight([x0, y1 - r], [x0, y0 + r]), arc([x0 + r, y0 + r], r, 2 * h, 3 * h),
    ])


def _add_ring(world, xs, ys, ids, to_global) -> None:
    ring = _ring_path(xs, ys)
    ring_nodes = [(k, v) for k, v in ids.items() if k[0] in (0, len(xs) - 1) or k[1] in (0, len(ys) - 1)]
    local = {v: np.array([xs[k[0]], ys[k[1]]]) for k, v in ring_nodes}
    order = sorted(local, key=lambda v: ring.project(local[v]))
    pos = {v: ring.project(local[v]) for v in order}
    loop = concat([ring, ring])
    L = ring.length
    for a, b in zip(order, order[1:] + order[:1]):
        s0, s1 = pos[a], pos[b]
        if s1 <= s0:
            s1 += L
        piece = loop.resampled(s0 + HALF_ROAD, s1 - HALF_ROAD)
        _add_road(world, Path2D(to_global(piece.pts)), a, b)


def _add_interior(world, xs, ys, ids, to_global, n, m) -> None:
    def edge(p, q):
        a, b = ids[p], ids[q]
        pa, pb = np.array([xs[p[0]], ys[p[1]]]), np.array([xs[q[0]], ys[q[1]]])
        d = (pb - pa) / np.linalg.norm(pb - pa)
        _add_road(world, Path2D(to_global(straight(pa + d * HALF_ROAD, pb - d * HALF_ROAD).pts)), a, b)

    for j in range(1, m - 1):
        for i in range(n - 1):
            edge((i, j), (i + 1, j))
    for i in range(1, n - 1):
        for j in range(m - 1):
            edge((i, j), (i, j + 1))


def _build_lanes(world: World) -> None:
    for r, road in enumerate(world.roads):
        for forward in (True, False):
            base = road.path if forward else road.path.reversed()
            ends = (road.a, road.arm_a, road.b, road.arm_b) if forward else (road.b, road.arm_b, road.a, road.arm_a)
            for k in (0, 1):
                path = base.offset(-(LANE_W / 2 + k * LANE_W)).trimmed(LANE_TRIM, LANE_TRIM)
                world.lanes.append(Lane(path, r, forward, k, *ends))


def turn_kind(in_arm: int, out_arm: int) -> str | None:
    """Movement from a lane arriving on arm `in_arm` to one leaving on `out_arm` (None: U-turn)."""
    heading = (in_arm + 2) % 4
    return {heading: "straight", (heading + 1) % 4: "left", (heading + 3) % 4: "right"}.get(out_arm)


def _build_connectors(world: World) -> None:
    outgoing: dict[int, list[int]] = {}
    for li, lane in enumerate(world.lanes):
        outgoing.setdefault(lane.from_node, []).append(li)
    for li, lane in enumerate(world.lanes):
        world.successors[li] = []
        for lo in outgoing.get(lane.to_node, []):
            out = world.lanes[lo]
            kind = turn_kind(lane.to_arm, out.from_arm)
            if kind is None or (kind == "left" and (lane.k, out.k) != (0, 0)) \
                    or (kind == "right" and (lane.k, out.k) != (1, 1)) or (kind == "straight" and lane.k != out.k):
                continue
            p0, p1 = lane.path.pts[-1], out.path.pts[0]
            h0, h1 = float(lane.path.yaw(lane.path.length - 0.5)), float(out.path.yaw(0.5))
            world.successors[li].append(len(world.connectors))
            world.connectors.append(Connector(bezier_connector(p0, h0, p1, h1), lane.to_node, li, lo, kind))


def _add_buildings(world, xs, ys, to_global, rng) -> None:
    road_pts = np.concatenate([r.path.pts for r in world.roads] + [n.xy[None] for n in world.nodes])
    tree = cKDTree(road_pts)
    clear = HALF_ROAD + WALK_W + 2.0
    cands = []
    for i in range(len(xs) - 1):
        for j in range(len(ys) - 1):
            x0, x1 = xs[i] + clear, xs[i + 1] - clear
            y0, y1 = ys[j] + clear, ys[j + 1] - clear
            nx, ny = rng.integers(1, 4), rng.integers(1, 3)
            gx = np.linspace(x0, x1, nx + 1)
            gy = np.linspace(y0, y1, ny + 1)
            for a in range(nx):
                for b in range(ny):
                    cands.append((gx[a] + 2, gx[a + 1] - 2, gy[b] + 2, gy[b + 1] - 2))
    out = 2 * clear
    for lo, hi, fixed, along_x in ((xs[0], xs[-1], ys[0] - out, True), (xs[0], xs[-1], ys[-1] + out, True),
                                   (ys[0], ys[-1], xs[0] - out, False), (ys[0], ys[-1], xs[-1] + out, False)):
        edges = np.cumsum(rng.uniform(18, 40, 20)) + lo - 20
        for e0, e1 in zip(edges[:-1], edges[1:]):
            if e0 > hi + 20:
                break
            depth = rng.uniform(10, 18)
            sign = -1 if fixed < (ys[0] if along_x else xs[0]) else 1
            f0, f1 = sorted((fixed, fixed + sign * depth))
            cands.append((e0 + 1.5, e1 - 1.5, f0, f1) if along_x else (f0, f1, e0 + 1.5, e1 - 1.5))
    for x0, x1, y0, y1 in cands:
        if x1 - x0 < 6 or y1 - y0 < 6:
            continue
        ring = np.array([[x, y] for x in np.linspace(x0, x1, 8) for y in (y0, y1)]
                        + [[x, y] for y in np.linspace(y0, y1, 8) for x in (x0, x1)])
        if tree.query(to_global(ring))[0].min() < clear:
            continue
        center = to_global([(x0 + x1) / 2, (y0 + y1) / 2])[0]
        world.buildings.append(Building(center, (y1 - y0, x1 - x0), world.rotation,
                                        float(rng.uniform(7, 35)), int(rng.integers(0, 4))))
