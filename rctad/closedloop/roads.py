"""Where the closed-loop scenarios happen on a synthetic world: the ego's road, a crossing road at the
next intersection, and the drivable area.

* Ego road ("auto"): the lowest-numbered inner (k = 0) lane of the world that is straight, at least
  MIN_LANE metres long and runs straight on through a 4-way intersection into another straight lane;
  or the lane the scenario file names. The route is that lane, its straight connector and the lanes
  straight on after it (rctad.synth.motion.random_route with the first movement "straight").
* Crossing road (side scenarios): at the node ending the ego's lane, the inner lane arriving from the
  ego's right (driving on the right, the near side) that goes straight across; its route likewise.
* Drivable area: every road's carriageway (both directions, kerb to kerb: lanes and parking strips,
  HALF_ROAD each side of the centre line, trimmed at the intersection boxes) and every intersection
  box, as one shapely geometry.
"""
from __future__ import annotations

import numpy as np
from shapely import Polygon, unary_union
from shapely.prepared import prep

from rctad.errors import UserError
from rctad.synth.motion import Route, random_route
from rctad.synth.paths import strip_polygon
from rctad.synth.world import HALF_ROAD, World

MIN_LANE = 70.0
ROUTE_RNG_SEED = 0          # the route's later movements: fixed, so a scenario's road never changes
_AREAS: dict = {}


def is_straight(world: World, lane: int, tol: float = 0.02) -> bool:
    path = world.lanes[lane].path
    s = np.linspace(1.0, path.length - 1.0, 20)
    return float(np.max(path.curvature(s))) < tol


def _straight_successor(world: World, lane: int) -> int | None:
    for c in world.successors[lane]:
        conn = world.connectors[c]
        if conn.turn == "straight" and is_straight(world, conn.lane_out):
            return c
    return None


def _four_way(world: World, lane: int) -> bool:
    return len(world.nodes[world.lanes[lane].to_node].arms) == 4


def pick_lane(world: World, lane: int | None, need_crossing: bool) -> int:
    """The ego's lane (module doc); UserError for a named lane that does not fit."""
    if lane is not None:
        if not 0 <= lane < len(world.lanes):
            raise UserError(f"lane {lane} is not on the {world.location} map (it has lanes 0..{len(world.lanes) - 1})")
        if _straight_successor(world, lane) is None or (need_crossing and crossing_lane(world, lane) is None):
            raise UserError(f"lane {lane} of {world.location} does not run straight on through an intersection"
                            f"{' with a crossing road' if need_crossing else ''}; name another or use \"auto\"")
        return lane
    for i, ln in enumerate(world.lanes):
        if ln.k == 0 and ln.path.length >= MIN_LANE and is_straight(world, i) and _four_way(world, i) \
                and _straight_successor(world, i) is not None and (not need_crossing or crossing_lane(world, i) is not None):
            return i
    raise UserError(f"the {world.location} map has no straight lane into a 4-way intersection")


def route_from(world: World, lane: int, length: float) -> Route:
    return random_route(world, lane, np.random.default_rng(ROUTE_RNG_SEED), length, first_turn="straight")


def crossing_lane(world: World, lane: int) -> int | None:
    """The inner lane arriving at the ego lane's end node from the ego's right and going straight on."""
    ln = world.lanes[lane]
    heading = (ln.to_arm + 2) % 4                 # the arm the ego leaves by
    right_arm = (heading + 3) % 4                 # a car from the right arrives on this arm
    for i, other in enumerate(world.lanes):
        if other.to_node == ln.to_node and other.to_arm == right_arm and other.k == 0 \
                and is_straight(world, i) and _straight_successor(world, i) is not None:
            return i
    return None


def crossing_point(a: Route, b: Route) -> tuple[float, float]:
    """Arc lengths (on a, on b) of the point where two routes cross (nearest pair of 0.25 m samples)."""
    sa = np.arange(0.0, a.path.length, 0.25)
    sb = np.arange(0.0, b.path.length, 0.25)
    pa, pb = a.path.xy(sa), b.path.xy(sb)
    d = np.linalg.norm(pa[:, None] - pb[None], axis=-1)
    i, j = np.unravel_index(int(np.argmin(d)), d.shape)
    if d[i, j] > 1.0:
        raise UserError("the crossing road does not meet the ego's route")
    return float(sa[i]), float(sb[j])


def drivable_area(world: World):
    """The world's drivable area (module doc) as a prepared shapely geometry (cached per world)."""
    key = id(world)
    if key not in _AREAS or _AREAS[key][0] is not world:
        polys = [Polygon(strip_polygon(r.path, HALF_ROAD, -HALF_ROAD)) for r in world.roads]
        polys += [Polygon(b) for b in world.intersection_boxes()]
        _AREAS[key] = (world, prep(unary_union([p.buffer(0) for p in polys]).buffer(0.05)))
    return _AREAS[key][1]


def inside_drivable(world: World, corners: np.ndarray) -> np.ndarray:
    """(T, 4, 2) box corners -> (T,) bool: all four corners on the drivable area."""
    from shapely import points
    area = drivable_area(world)
    flat = points(np.asarray(corners, float).reshape(-1, 2))
    return np.array([area.contains(p) for p in flat]).reshape(len(corners), 4).all(axis=1)
