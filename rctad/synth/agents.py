"""Agents of one scene: the ego drive plus objects of all 10 detection classes moving plausibly.

Every scene gets, by construction, a roadside set on the ego's first road segment that holds one
object of each of the 10 classes within a few metres of the ego's path (parked car, truck, trailer,
construction vehicle with cones and barriers, a stopped bus across the road, parked bicycle and
motorcycle and a standing pedestrian on the walkway), so every split contains every class with
lidar points. Around it: vehicles following lanes at varied speeds, stopping and turning (some
trucks tow trailers), parked vehicles, pedestrians walking the walkways, crossing at zebra
crossings or standing, and extra cone / barrier groups. Newcomers that would collide with the ego
or an accepted agent at any key frame are rejected.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from rctad.geometry import EGO_BOX
from rctad.synth.classes import CLASSES, PEDESTRIAN_CATEGORIES, attribute_for, sample_colours, sample_size
from rctad.synth.collide import Occupancy, footprints
from rctad.synth.drive import Obstacle, Vehicle, drive
from rctad.synth.ego import ego_rects, ego_vehicle, frame_events
from rctad.synth.episode import play
from rctad.synth.frenet import footprint_bounds, speed_along
from rctad.synth.idm import allowed_speed
from rctad.synth.motion import KEYFRAME_DT, ego_route, lanes_near, poses_along, random_route
from rctad.synth.world import HALF_ROAD, PARK_W, WALK_W, World

NEAR = 160.0                    # agents are seeded within this radius of the ego's start


@dataclass
class Agent:
    cls: str                    # detection class
    category: str               # nuScenes category name
    wlh: tuple                  # (w, l, h) m
    poses: np.ndarray           # (T, 3) x, y, yaw in the global frame
    speed: np.ndarray           # (T,) m/s
    parked: bool = False
    rider: bool = True
    colours: tuple = ()         # band colours, bottom to top
    top: tuple = ()
    body: tuple | None = None   # (lateral offset, w, l, h) of the drawn solid inside the box (None: the box)
    role: str = ""              # the part it plays in an ego event (events.py), "" for background

    def attributes(self) -> list[str]:
        return [attribute_for(self.cls, float(v), self.parked, self.rider) for v in self.speed]


@dataclass
class Scene:
    index: int
    name: str
    location: str
    ego: np.ndarray             # (T, 3) x, y, yaw
    ego_speed: np.ndarray       # (T,)
    agents: list
    lighting: dict
    events: list = field(default_factory=list)      # per key frame {"event", "cause", "distance"} (ego.py)
    event_log: list = field(default_factory=list)   # [(slot, kind, outcome)] of the drawn events


def _static(poses_xyyaw, n_steps: int) -> np.ndarray:
    return np.repeat(np.asarray(poses_xyyaw, float)[None], n_steps, axis=0)


class _Builder:
    def __init__(self, world: World, n_steps: int, rng: np.random.Generator, origin: np.ndarray):
        self.world, self.n, self.rng, self.agents = world, n_steps, rng, []
        self.occ = Occupancy(n_steps)
        self.origin = origin
        self.ego = None

    def set_ego(self, poses: np.ndarray) -> None:
        self.ego = poses
        self.occ.add(ego_rects(poses, 0.3))

    def add(self, cls: str, poses: np.ndarray, speed=None, parked=False, rider=True, category=None,
            scale: float = 1.0, force: bool = False, follower=None, wlh=None, role: str = "") -> bool:
        """Accept an agent unless it collides; `follower` (poses, cls) is a towed trailer."""
        category = category or CLASSES[cls].category
        wlh = wlh or sample_size(cls, self.rng, scale if rider else 0.8 * scale)
        rects = [footprints(poses, wlh[:2], 0.15)]
        trailer = None
        if follower is not None:
            twlh = sample_size("trailer", self.rng)
            trailer = (follower(wlh[1], twlh[1]), twlh)
            rects.append(footprints(trailer[0], twlh[:2], 0.15))
        if force:
            for r in rects:
                self.occ.add(r)
        elif not self.occ.try_add(rects):
            return False
        speed = np.zeros(self.n) if speed is None else speed
        cols, top = sample_colours(cls, self.rng, category)
        if not rider:
            cols, top = tuple(cols[0] for _ in cols), cols[0]
        self.agents.append(Agent(cls, category, wlh, poses, speed, parked, rider, cols, top, role=role))
        if trailer is not None:
            cols, top = sample_colours("trailer", self.rng)
            self.agents.append(Agent("trailer", CLASSES["trailer"].category, trailer[1], trailer[0], speed,
                                     False, True, cols, top))
        return True


def _pedestrian_category(rng) -> tuple[str, float]:
    p = np.array([w for _, w, _ in PEDESTRIAN_CATEGORIES])
    i = int(rng.choice(len(p), p=p / p.sum()))
    return PEDESTRIAN_CATEGORIES[i][0], PEDESTRIAN_CATEGORIES[i][2]


def _roadside_set(b: _Builder, lane_path, s0: float, lane_offset: float) -> None:
    """One object of each class along the ego's first lane (forced: it is placed before traffic)."""
    n, rng = b.n, b.rng
    kerb = HALF_ROAD - lane_offset               # lateral distance from the lane to the kerb

    def place(cls, s, lateral, yaw_off=0.0, **kw):
        xy = lane_path.xy([s])[0]
        yaw = float(lane_path.yaw([s])[0])
        nrm = np.array([-np.sin(yaw), np.cos(yaw)])
        b.add(cls, _static([*(xy + lateral * nrm), yaw + yaw_off], n), force=True, **kw)

    s = s0 + 12.0
    seq = [("barrier", 0.5, np.pi / 2), ("traffic_cone", 0.45, 0), ("traffic_cone", 0.45, 0),
           ("construction_vehicle", 6.4, 0), ("car", 4.6, 0), ("truck", 6.9, 0), ("trailer", 12.0, 0)]
    for cls, length, yaw_off in seq:      # in the parking strip, 0.3 m clear of the lane (wide ones on the kerb)
        wlh = sample_size(cls, rng)
        across = wlh[0] if yaw_off == 0 else wlh[1]
        s += length / 2 + 0.8
        place(cls, s, -(kerb - PARK_W + 0.3 + across / 2), yaw_off, parked=True, wlh=wlh)
        s += length / 2 + 0.8
    place("bus", s0 + 24.0, HALF_ROAD + lane_offset - 1.6, np.pi)        # stopped, other side
    walk = -(kerb + WALK_W / 2)
    place("bicycle", s0 + 16.0, walk, 0.3, rider=False)
    place("motorcycle", s0 + 19.0, walk, -0.2, rider=False)
    cat, scale = _pedestrian_category(rng)
    place("pedestrian", s0 + 22.0, walk, float(rng.uniform(-3, 3)), category=cat, scale=scale)


_MOVING = (("car", 0.5, 6, 12), ("truck", 0.1, 5, 9), ("bus", 0.08, 5, 8), ("construction_vehicle", 0.04, 3, 6),
           ("motorcycle", 0.1, 6, 12), ("bicycle", 0.1, 3, 5.5), ("tow", 0.08, 5, 8))
_PARKED = (("car", 0.65), ("truck", 0.12), ("trailer", 0.08), ("construction_vehicle", 0.05),
           ("motorcycle", 0.05), ("bicycle", 0.05))


def _pick(rng, table):
    p = np.array([row[1] for row in table])
    return table[int(rng.choice(len(table), p=p / p.sum()))]


def _moving_vehicles(b: _Builder, count: int) -> None:
    """Traffic on random routes, each following what is ahead of it (the ego and every agent already
    placed) by the car-following rule (drive.py); one that still collides is rejected."""
    rng, world = b.rng, b.world
    lanes = lanes_near(world, b.origin, NEAR)
    for _ in range(count):
        cls, _, vlo, vhi = _pick(rng, _MOVING)
        cruise = float(rng.uniform(vlo, vhi))
        lane = lanes[int(rng.integers(len(lanes)))]
        route = random_route(world, lane, rng, cruise * b.n * KEYFRAME_DT + 60)
        lag = 12.0 if cls == "tow" else 0.0
        s_start = lag + float(rng.uniform(0, max(1.0, world.lanes[lane].path.length - 5)))
        wlh = sample_size("truck" if cls == "tow" else cls, rng)
        grid_s, grid_v = allowed_speed(route.path, cruise, 2.0)
        car = Vehicle(route.path, s_start, float(np.interp(s_start, grid_s, grid_v)), cruise,
                      front=wlh[1] / 2, back=-wlh[1] / 2, half_width=wlh[0] / 2)
        driven = drive(car, _obstacles_on(b, route.path), b.n)
        s, v = driven.s, driven.v
        poses = poses_along(route.path, s)
        if cls == "tow":
            def follower(l_truck, l_trailer, s=s, path=route.path):
                return poses_along(path, np.maximum(s - (l_truck + l_trailer) / 2 - 0.8, 0.0))
            b.add("truck", poses, v, follower=follower, wlh=wlh)
        else:
            b.add(cls, poses, v, wlh=wlh)


def _obstacles_on(b: _Builder, path) -> list[Obstacle]:
    """The ego and every placed agent that comes within 15 m of `path`, as obstacles on it."""
    tree = cKDTree(path.pts)
    out = []
    if b.ego is not None:
        c = b.ego.copy()
        c[:, :2] += EGO_BOX.center_offset * np.stack([np.cos(b.ego[:, 2]), np.sin(b.ego[:, 2])], 1)
        out.append(_obstacle(path, -1, c, (EGO_BOX.width, EGO_BOX.length)))
    for i, a in enumerate(b.agents):
        if tree.query(a.poses[:, :2])[0].min() < 15.0:
            out.append(_obstacle(path, i, a.poses, a.wlh[:2]))
    return out


def _obstacle(path, index: int, poses: np.ndarray, wl) -> Obstacle:
    bounds = footprint_bounds(path, poses, wl)
    return Obstacle(index, bounds, speed_along(bounds, KEYFRAME_DT))


def _parked(b: _Builder, count: int) -> None:
    rng, world = b.rng, b.world
    roads = [i for i, r in enumerate(world.roads) if np.linalg.norm(r.path.xy([r.path.length / 2])[0] - b.origin) < NEAR]
    for _ in range(count):
        cls = _pick(rng, _PARKED)[0]
        road = world.roads[roads[int(rng.integers(len(roads)))]]
        s = float(rng.uniform(8, road.path.length - 8))
        side = 1 if rng.random() < 0.5 else -1
        w = CLASSES[cls].wlh[0]
        cyc = cls in ("bicycle", "motorcycle")
        lateral = side * (HALF_ROAD + WALK_W * 0.3 if cyc else HALF_ROAD - w / 2 - 0.2)
        xy = road.path.xy([s])[0]
        yaw = float(road.path.yaw([s])[0])
        nrm = np.array([-np.sin(yaw), np.cos(yaw)])
        yaw += (np.pi if side > 0 else 0.0) + (float(rng.normal(0, 0.3)) + np.pi / 2 if cyc else float(rng.normal(0, 0.03)))
        b.add(cls, _static([*(xy + lateral * nrm), yaw], b.n), parked=not cyc, rider=not cyc)


def _pedestrians(b: _Builder, count: int) -> None:
    rng, world, n = b.rng, b.world, b.n
    walks = [p for p in world.walk_paths() if np.linalg.norm(p.xy([p.length / 2])[0] - b.origin) < NEAR]
    crossings = [c for c in world.crossings() if np.linalg.norm(c["center"] - b.origin) < NEAR]
    t = np.arange(n) * KEYFRAME_DT
    for _ in range(count):
        cat, scale = _pedestrian_category(rng)
        kind = rng.random()
        if kind < 0.3 and crossings:
            c = crossings[int(rng.integers(len(crossings)))]
            p0, p1 = (c["p0"], c["p1"]) if rng.random() < 0.5 else (c["p1"], c["p0"])
            wait, v = float(rng.uniform(0, 8)), float(rng.uniform(1.1, 1.6))
            dist = np.linalg.norm(p1 - p0)
            along = np.clip((t - wait) * v, 0, dist)
            xy = p0 + along[:, None] * (p1 - p0) / dist
            yaw = np.full(n, np.arctan2(*(p1 - p0)[::-1]))
            speed = np.where((t > wait) & (along < dist), v, 0.0)
        else:
            path = walks[int(rng.integers(len(walks)))]
            v = float(rng.uniform(0.9, 1.7)) if kind < 0.8 else 0.0
            s0 = float(rng.uniform(0, path.length))
            sgn = 1 if rng.random() < 0.5 else -1
            s = np.clip(s0 + sgn * v * t, 0, path.length)
            xy = path.xy(s)
            yaw = path.yaw(s) + (0 if sgn > 0 else np.pi) if v > 0 else np.full(n, float(rng.uniform(-np.pi, np.pi)))
            speed = np.abs(np.gradient(s, KEYFRAME_DT)) if v > 0 else np.zeros(n)
        b.add("pedestrian", np.concatenate([xy, np.asarray(yaw)[:, None] * np.ones((n, 1))], axis=1),
              speed, category=cat, scale=scale)


def _static_groups(b: _Builder, count: int) -> None:
    rng, world = b.rng, b.world
    roads = [r for r in world.roads if np.linalg.norm(r.path.xy([r.path.length / 2])[0] - b.origin) < NEAR]
    for _ in range(count):
        road = roads[int(rng.integers(len(roads)))]
        cls = "traffic_cone" if rng.random() < 0.6 else "barrier"
        side = 1 if rng.random() < 0.5 else -1
        s = float(rng.uniform(10, road.path.length - 20))
        for _ in range(int(rng.integers(2, 6))):
            xy = road.path.xy([s])[0]
            yaw = float(road.path.yaw([s])[0])
            nrm = np.array([-np.sin(yaw), np.cos(yaw)])
            b.add(cls, _static([*(xy + side * (HALF_ROAD - 0.8) * nrm), yaw + (np.pi / 2 if cls == "barrier" else 0)], b.n))
            s += float(rng.uniform(1.5, 3.0)) if cls == "traffic_cone" else 2.7


def lighting(rng: np.random.Generator) -> dict:
    """Per-scene light: sun direction, ambient / diffuse, exposure, tint, sky and haze colours."""
    az, el = float(rng.uniform(-np.pi, np.pi)), float(rng.uniform(0.25, 1.2))
    dusk = rng.random() < 0.2
    tint = np.array([1.08, 0.95, 0.82]) if dusk else rng.uniform(0.93, 1.07, 3)
    sky_top = np.array([70, 110, 190]) * rng.uniform(0.8, 1.15)
    sky_bottom = np.array([190, 205, 225]) * rng.uniform(0.85, 1.1)
    if dusk:
        sky_top, sky_bottom = np.array([60, 60, 110]), np.array([230, 160, 110])
    return {"sun": [np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)],
            "ambient": float(rng.uniform(0.35, 0.55)), "diffuse": float(rng.uniform(0.45, 0.7)),
            "exposure": float(rng.uniform(0.7, 1.15) * (0.8 if dusk else 1.0)), "tint": tint.tolist(),
            "sky_top": np.clip(sky_top, 0, 255).tolist(), "sky_bottom": np.clip(sky_bottom, 0, 255).tolist(),
            "fog": float(rng.uniform(180, 450))}


def build_scene(world: World, index: int, name: str, n_steps: int, rng: np.random.Generator,
                kinds: list[str] = ()) -> Scene:
    """The ego's episode (its events, episode.py) and all agents of one scene (deterministic in rng)."""
    route, lane, s0, cruise = ego_route(world, index, n_steps, rng)
    ln = world.lanes[lane]
    b = _Builder(world, n_steps, rng, route.path.xy([s0])[0])
    _roadside_set(b, ln.path, s0, 1.75 + 3.5 * ln.k)
    grid_s, grid_v = allowed_speed(route.path, cruise, 2.0)
    car = ego_vehicle(route, ln.k, s0, float(np.interp(s0, grid_s, grid_v)), cruise)
    first = len(b.agents)
    ep = play(world, car, route, ln.k, list(kinds), b.occ.rects, first, n_steps, rng)
    for a in ep.actors:
        b.add(a.cls, a.poses, a.speed, parked=a.parked, rider=a.rider, category=a.category, force=True,
              wlh=a.wlh, role=a.role)
    b.set_ego(ep.poses)
    _static_groups(b, 2)
    _parked(b, 14)
    _moving_vehicles(b, 26)
    _pedestrians(b, 22)
    roles = {i: a.role for i, a in enumerate(b.agents) if a.role}
    speeds = {i: b.agents[i].speed for i in roles}
    events = frame_events(route, ep.driven, roles, speeds)
    return Scene(index, name, world.location, ep.poses, ep.driven.v, b.agents, lighting(rng), events,
                 ep.log.drawn)
