"""The ego of the reacting world: what it can see, how it drives (drive.py with lane changes), and why
each key frame is what it is (the event label of the sidecar table).

The ego reacts to an actor only while it can see it: the actor's centre within SENSE_RANGE of the
ego (SMALL_RANGE for people, cones and barriers) and the straight line between them crossing no building footprint (so nothing around a corner
or behind a block). Its box is the evaluation's ego box (rctad.geometry.EGO_BOX: 4.084 m x 1.85 m,
centred 1.443 m ahead of the pose), so the world's gaps are the gaps the planning metrics measure.
"""
from __future__ import annotations

import numpy as np
from shapely import STRtree, linestrings, polygons

from rctad.geometry import EGO_BOX
from rctad.synth.collide import footprints
from rctad.synth.drive import Driven, Obstacle, Vehicle, drive
from rctad.synth.events import CROSSER_MARGIN, Actor
from rctad.synth.frenet import footprint_bounds, speed_along
from rctad.synth.motion import Route
from rctad.synth.scripted import offset_poses
from rctad.synth.world import World

SENSE_RANGE = 50.0            # m, for vehicles
SMALL_RANGE = 30.0            # m, for people, cones and barriers (lidar returns thin out beyond)
FOLLOW_PULL = 0.15            # IDM interaction term above which a frame is "reacting to" its leader
EVENT_OF_ROLE = {"crosser": "yield", "obstacle": "obstacle", "cut-in": "cut-in", "pull-out": "pull-out",
                 "adjacent": "follow"}
_TREES: dict = {}


def ego_vehicle(route: Route, lane_k: int, s0: float, v0: float, cruise: float) -> Vehicle:
    return Vehicle(route.path, s0, v0, cruise, front=EGO_BOX.front, back=EGO_BOX.back,
                   half_width=EGO_BOX.width / 2, lane_offset=3.5 if lane_k == 1 else -3.5,
                   lane_ends=tuple(sp[1] for sp in route.spans))


def ego_poses(route: Route, driven: Driven) -> np.ndarray:
    """(T, 3) x, y, yaw of the driven ego."""
    return offset_poses(route.path, driven.s, driven.d, driven.dd_ds)


def ego_rects(poses: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """(T, 4, 2) the ego box at each pose (centred EGO_BOX.center_offset ahead of it)."""
    c = poses.copy()
    c[:, 0] += EGO_BOX.center_offset * np.cos(poses[:, 2])
    c[:, 1] += EGO_BOX.center_offset * np.sin(poses[:, 2])
    return footprints(c, (EGO_BOX.width, EGO_BOX.length), margin)


def _buildings(world: World) -> STRtree:
    if world.location not in _TREES or _TREES[world.location][0] is not world:
        rects = [footprints(np.array([[*b.center, b.yaw]]), b.wl)[0] for b in world.buildings]
        _TREES[world.location] = (world, STRtree(polygons(np.array(rects))))
    return _TREES[world.location][1]


def line_of_sight(world: World, origin: np.ndarray, targets: np.ndarray, ranges: np.ndarray | float = SENSE_RANGE
                  ) -> np.ndarray:
    """(2,) and (K, 2) -> (K,) bool: within range (per target) and no building footprint on the line."""
    near = np.linalg.norm(targets - origin, axis=1) <= ranges
    if not near.any():
        return near
    lines = linestrings(np.stack([np.broadcast_to(origin, targets.shape), targets], axis=1))
    hit = _buildings(world).query(lines, predicate="intersects")[0]
    blocked = np.zeros(len(targets), bool)
    blocked[hit] = True
    return near & ~blocked


def actor_obstacles(route: Route, actors: list[Actor], first_index: int) -> list[Obstacle]:
    """Obstacles on the ego's route, one per actor (a construction site's cones and barrier: one)."""
    out, groups = [], {}
    for j, a in enumerate(actors):
        b = footprint_bounds(route.path, a.poses, a.wlh[:2])
        standing = bool(np.all(a.speed < 0.05)) and a.role == "obstacle"
        key = (a.event, "site") if a.role == "obstacle" and a.cls in ("traffic_cone", "barrier") else (j,)
        if key in groups:
            g = out[groups[key]]
            g.bounds = np.stack([np.minimum(g.bounds[:, 0], b[:, 0]), np.maximum(g.bounds[:, 1], b[:, 1]),
                                 np.minimum(g.bounds[:, 2], b[:, 2]), np.maximum(g.bounds[:, 3], b[:, 3])], 1)
            continue
        groups[key] = len(out)
        margin = CROSSER_MARGIN if a.role == "crosser" else 0.3
        out.append(Obstacle(first_index + j, b, speed_along(b), margin, standing))
    return out


def drive_ego(world: World, car: Vehicle, route: Route, actors: list[Actor], first_index: int, n: int) -> Driven:
    """The ego's drive reacting to the actors it can see (module doc)."""
    obstacles = actor_obstacles(route, actors, first_index)
    index_of = {a_i: j for j, a_i in enumerate(range(first_index, first_index + len(actors)))}
    centres = np.stack([a.poses[:, :2] for a in actors]) if actors else np.zeros((0, n, 2))   # (A, T, 2)
    ranges = np.array([SENSE_RANGE if max(a.wlh[:2]) > 2.5 else SMALL_RANGE for a in actors])

    def sees(s: float, d: float, k: int) -> np.ndarray:
        pose = offset_poses(route.path, np.array([s]), np.array([d]))[0]
        visible = line_of_sight(world, pose[:2], centres[:, k], ranges)
        return np.array([visible[index_of[ob.index]] for ob in obstacles])

    return drive(car, obstacles, n, sees)


def frame_events(route: Route, driven: Driven, roles: dict[int, str], speeds: dict[int, np.ndarray]) -> list[dict]:
    """Per key frame: {"event", "cause" (agent index or -1), "distance" (m or None)}: the role of the
    leader acting on the ego (IDM interaction term >= FOLLOW_PULL), else "pass" during a lane change
    around an obstacle, else "turn" on a turning connector, else "free"."""
    rows = []
    for k in range(len(driven.s)):
        cause, gap = int(driven.cause[k]), float(driven.gap[k])
        if driven.passing[k] >= 0 and not (cause >= 0 and driven.pull[k] >= FOLLOW_PULL):
            rows.append({"event": "pass", "cause": int(driven.passing[k]), "distance": None})
            continue
        if cause >= 0 and driven.pull[k] >= FOLLOW_PULL:
            role = roles.get(cause, "")
            if role == "lead":
                event = "stop-for-lead" if min(speeds[cause][k], driven.v[k]) < 1.0 else "follow"
            else:
                event = EVENT_OF_ROLE.get(role, "follow")
            rows.append({"event": event, "cause": cause, "distance": round(max(gap, 0.0), 2)})
            continue
        turn = route.turn_at(float(driven.s[k]) + 3.0)
        rows.append({"event": "turn" if turn in ("left", "right") else "free", "cause": -1, "distance": None})
    return rows
