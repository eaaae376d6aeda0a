"""Objects of the nuScenes categories outside the ten detection classes, added to a built scene.

The devkit's `category_to_detection_name` maps none of these categories to a detection class, so they
never enter detection or tracking scores, but the devkit's bike-rack rule (`filter_eval_boxes` drops
bicycles / motorcycles whose centre lies in a `static_object.bicycle_rack` box) and SparseDrive's
all-category obstacles meet them. Per scene: pushable / pullable objects and debris on the walkways,
strollers, wheelchairs, personal mobility vehicles and animals on or along them, police cars and
ambulances parked or driving, and bicycle racks holding parked bicycles (category vehicle.bicycle:
these extra detection-class boxes are the ones the rack rule removes, from GT and predictions alike).

Rates (`RATES`, mean instances per scene, Poisson) are our estimate, not taken from nuScenes'
statistics: pushable / pullable objects the most frequent, emergency vehicles the rarest. On top,
scene i gets one `GUARANTEED[i % 7]` and scenes with i % 5 == 1 a bicycle rack (the default set's
val scenes, scene-0103 and scene-0916), so the 10-scene default holds every category.

Exactly today's world around them: the objects come from their own random stream (`STREAM`), are
appended after every existing agent (whose indices, hence tokens, stay), and a candidate is refused if
it collides with anything at any key frame, or if, seen from any of the seven sensors at any key frame,
it could stand in front of an annotated existing agent (`could_occlude`): so no existing agent loses a
pixel or a lidar point, and every existing annotation row keeps its visibility and num_lidar_pts.
"""
from __future__ import annotations

import numpy as np

from rctad.synth.agents import Agent, Scene
from rctad.synth.ego import ego_rects
from rctad.synth.classes import RACK_RAIL, object_class, sample_colours, sample_size
from rctad.synth.collide import Occupancy, footprints, overlaps
from rctad.synth.motion import KEYFRAME_DT, lanes_near, poses_along, random_route, speed_profile
from rctad.synth.rig import cameras, lidar_calibration
from rctad.synth.world import HALF_ROAD, WALK_W, World

STREAM = 16                     # the objects' generator: default_rng([seed, scene index, STREAM])
RATES = {"pushable_pullable": 1.2, "debris": 0.5, "bicycle_rack": 0.2, "stroller": 0.2, "animal": 0.2,
         "personal_mobility": 0.15, "wheelchair": 0.1, "police": 0.15, "ambulance": 0.05}
GUARANTEED = ("animal", "stroller", "wheelchair", "personal_mobility", "police", "ambulance", "debris")
RACK_SCENES = (5, 1)            # scene i with i % 5 == 1 gets a bicycle rack
REACH = 60.0                    # objects are placed within this distance of the ego at some key frame
ANGLE_MARGIN = 0.01             # rad added to each side of an angular extent in the occlusion test
TRIES = 40                      # candidates per object before giving up
RACK_SLOT = 0.8                 # m of rack length per parked bicycle
_WALKERS = {"stroller": (1.0, 1.4, 0.8), "wheelchair": (0.8, 1.2, 0.7), "personal_mobility": (2.5, 4.5, 1.0),
            "animal": (0.5, 1.5, 0.5)}   # speed range (m/s), share moving


def sensor_origins(ego: np.ndarray) -> np.ndarray:
    """(T, 7, 2) global xy of the six cameras and LIDAR_TOP at each key frame."""
    local = np.array([c.translation[:2] for c in cameras((900, 1600))] + [lidar_calibration()[0][:2]])
    c, s = np.cos(ego[:, 2:3]), np.sin(ego[:, 2:3])
    x = c * local[None, :, 0] - s * local[None, :, 1] + ego[:, 0:1]
    y = s * local[None, :, 0] + c * local[None, :, 1] + ego[:, 1:2]
    return np.stack([x, y], -1)


def angular_extent(corners: np.ndarray, origins: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rectangles (..., T, 4, 2) seen from origins (T, S, 2) -> mid azimuth, half width, nearest and
    farthest distance, each (..., T, S). Nearest: to the rectangle (0 inside); farthest: to a corner."""
    d = corners[..., :, None, :, :] - origins[:, :, None, :]                  # (..., T, S, 4, 2)
    az = np.arctan2(d[..., 1], d[..., 0])
    ref = np.arctan2(d[..., 1].mean(-1), d[..., 0].mean(-1))
    rel = np.angle(np.exp(1j * (az - ref[..., None])))
    mid = ref + (rel.max(-1) + rel.min(-1)) / 2
    half = (rel.max(-1) - rel.min(-1)) / 2
    far = np.linalg.norm(d, axis=-1).max(-1)
    return mid, half, _nearest(corners, origins), far


def _nearest(corners: np.ndarray, origins: np.ndarray) -> np.ndarray:
    """Distance from each origin to each rectangle (..., T, S), via its centre, axes and half sizes."""
    centre = corners.mean(-2)                                                 # (..., T, 2)
    ax = (corners[..., 0, :] - corners[..., 1, :])                            # along the length
    ay = (corners[..., 0, :] - corners[..., 3, :])                            # along the width
    hl, hw = np.linalg.norm(ax, axis=-1) / 2, np.linalg.norm(ay, axis=-1) / 2
    ux, uy = ax / np.maximum(2 * hl, 1e-9)[..., None], ay / np.maximum(2 * hw, 1e-9)[..., None]
    d = origins - centre[..., :, None, :]                                     # (..., T, S, 2)
    lx = np.abs((d * ux[..., None, :]).sum(-1)) - hl[..., None]
    ly = np.abs((d * uy[..., None, :]).sum(-1)) - hw[..., None]
    return np.hypot(np.maximum(lx, 0.0), np.maximum(ly, 0.0))


class Protected:
    """The annotated existing agents' angular extents from every sensor at every key frame."""

    def __init__(self, scene: Scene, indices: list[int]):
        self.origins = sensor_origins(scene.ego)
        if indices:
            rects = np.stack([footprints(scene.agents[i].poses, scene.agents[i].wlh[:2]) for i in indices])
            self.mid, self.half, _, self.far = angular_extent(rects, self.origins)     # (A, T, S)
        else:
            self.mid = self.half = self.far = np.zeros((0,) + self.origins.shape[:2])

    def could_occlude(self, rects: np.ndarray) -> bool:
        """True if the rectangles (T, 4, 2) could hide part of a protected agent from some sensor at
        some key frame: their angular extents overlap and the newcomer's nearest point is nearer than the
        agent's farthest corner (a conservative test: lidar rays and the painter's order both obey it)."""
        mid, half, near, _ = angular_extent(rects, self.origins)                         # (T, S)
        gap = np.abs(np.angle(np.exp(1j * (self.mid - mid[None]))))
        overlap = gap < self.half + half[None] + 2 * ANGLE_MARGIN
        return bool((overlap & (near[None] < self.far)).any())


class _Placer:
    def __init__(self, scene: Scene, world: World, rng: np.random.Generator, protected_indices: list[int]):
        self.scene, self.world, self.rng, self.n = scene, world, rng, len(scene.ego)
        self.occ = Occupancy(self.n)
        self.occ.add(ego_rects(scene.ego, 0.3))
        for a in scene.agents:
            self.occ.add(footprints(a.poses, a.wlh[:2], 0.15))
        self.protected = Protected(scene, protected_indices)
        self.walks = world.walk_paths()

    def accept(self, agents: list[Agent], box: Agent) -> bool:
        """Append `agents` if `box` (the group's outline) is near the ego, free and occludes nothing."""
        ego = self.scene.ego[:, :2]
        if np.min(np.linalg.norm(box.poses[:, :2] - ego, axis=1)) > REACH:
            return False
        if self.protected.could_occlude(footprints(box.poses, box.wlh[:2])):
            return False
        rects = footprints(box.poses, box.wlh[:2], 0.15)
        if not self._free(rects):
            return False
        self.occ.add(rects)
        self.scene.agents.extend(agents)
        return True

    def _free(self, rects: np.ndarray) -> bool:
        """`Occupancy.free`, tested only against the footprints that come near (same answer, faster)."""
        occ = self.occ.rects                                                  # (K, T, 4, 2)
        centre, c = occ.mean(-2), rects.mean(-2)                              # (K, T, 2), (T, 2)
        radius = np.linalg.norm(occ - centre[..., None, :], axis=-1).max(-1)  # (K, T)
        r = np.linalg.norm(rects - c[:, None], axis=-1).max(-1)               # (T,)
        near = (np.linalg.norm(centre - c[None], axis=-1) <= radius + r[None] + 1e-6).any(-1)
        return not overlaps(occ[near], rects).any()

    def make(self, cls: str, poses: np.ndarray, speed=None, parked=False, rider=True, body=None) -> Agent:
        wlh = sample_size(cls, self.rng, 1.0 if rider else 0.8)
        cols, top = sample_colours(cls, self.rng)
        if not rider:
            cols, top = tuple(cols[0] for _ in cols), cols[0]
        speed = np.zeros(self.n) if speed is None else speed
        return Agent(cls, object_class(cls).category, wlh, poses, speed, parked, rider, cols, top, body)

    def _near_road_spot(self) -> tuple[np.ndarray, float, np.ndarray] | None:
        """(road point, road yaw, left normal) near the ego's path at a random key frame."""
        k = int(self.rng.integers(self.n))
        ego_xy = self.scene.ego[k, :2]
        roads = [r for r in self.world.roads
                 if np.linalg.norm(r.path.xy([r.path.project(ego_xy)])[0] - ego_xy) < 25.0]
        if not roads:
            return None
        road = roads[int(self.rng.integers(len(roads)))]
        s = float(np.clip(road.path.project(ego_xy) + self.rng.uniform(-45, 45), 2.0, road.path.length - 2.0))
        yaw = float(road.path.yaw([s])[0])
        return road.path.xy([s])[0], yaw, np.array([-np.sin(yaw), np.cos(yaw)])

    def static(self, cls: str) -> bool:
        """A pushable / pullable object or debris on a walkway (debris also in the parking strip)."""
        spot = self._near_road_spot()
        if spot is None:
            return False
        xy, yaw, nrm = spot
        side = 1.0 if self.rng.random() < 0.5 else -1.0
        if cls == "debris" and self.rng.random() < 0.4:
            lateral = HALF_ROAD - 1.2
        else:
            lateral = HALF_ROAD + WALK_W * float(self.rng.uniform(0.2, 0.8))
        pose = [*(xy + side * lateral * nrm), yaw + float(self.rng.uniform(-np.pi, np.pi))]
        a = self.make(cls, np.repeat(np.array(pose)[None], self.n, 0))
        return self.accept([a], a)

    def rack(self) -> bool:
        """A bicycle rack on a walkway: its box spans the rack area, the rail runs along its far edge and
        2-5 parked bicycles stand across it, their centres inside the box (the devkit's rule)."""
        spot = self._near_road_spot()
        if spot is None:
            return False
        xy, yaw, nrm = spot
        side = 1.0 if self.rng.random() < 0.5 else -1.0
        n_bikes = int(self.rng.integers(2, 6))
        w, h = 2.0, 1.3
        length = n_bikes * RACK_SLOT + 0.4
        centre = xy + side * (HALF_ROAD + WALK_W / 2) * nrm
        heading = yaw if side > 0 else yaw + np.pi          # the box's left (+y) side faces away from the road
        rail = (w / 2 - RACK_RAIL[0] / 2 - 0.03, RACK_RAIL[0], length - 0.2, RACK_RAIL[1])
        rack = self.make("bicycle_rack", np.repeat(np.array([*centre, heading])[None], self.n, 0), body=rail)
        rack.wlh = (w, length, h)
        fwd, left = np.array([np.cos(heading), np.sin(heading)]), np.array([-np.sin(heading), np.cos(heading)])
        bikes = []
        for j in range(n_bikes):
            at = centre + fwd * (-length / 2 + 0.2 + RACK_SLOT * (j + 0.5)) - left * 0.15
            bike_yaw = heading + np.pi / 2 + float(self.rng.normal(0, 0.05))
            bikes.append(self.make("bicycle", np.repeat(np.array([*at, bike_yaw])[None], self.n, 0), rider=False))
        return self.accept([rack, *bikes], rack)

    def walker(self, cls: str) -> bool:
        """A stroller, wheelchair, personal mobility vehicle or animal walking a walkway, or standing."""
        t = np.arange(self.n) * KEYFRAME_DT
        lo, hi, share = _WALKERS[cls]
        k = int(self.rng.integers(self.n))
        ego_xy = self.scene.ego[k, :2]
        walks = [p for p in self.walks
                 if np.linalg.norm(p.xy([p.project(ego_xy)])[0] - ego_xy) < 30.0]
        if not walks:
            return False
        path = walks[int(self.rng.integers(len(walks)))]
        s0 = float(np.clip(path.project(ego_xy) + self.rng.uniform(-45, 45), 0.0, path.length))
        v = float(self.rng.uniform(lo, hi)) if self.rng.random() < share else 0.0
        sgn = 1.0 if self.rng.random() < 0.5 else -1.0
        s = np.clip(s0 + sgn * v * t, 0.0, path.length)
        xy = path.xy(s)
        yaw = path.yaw(s) + (0.0 if sgn > 0 else np.pi) if v > 0 else np.full(self.n, float(self.rng.uniform(-np.pi, np.pi)))
        speed = np.abs(np.gradient(s, KEYFRAME_DT)) if v > 0 else np.zeros(self.n)
        a = self.make(cls, np.concatenate([xy, np.asarray(yaw)[:, None]], axis=1), speed)
        return self.accept([a], a)

    def emergency(self, cls: str) -> bool:
        """A police car or ambulance, driving a lane near the ego or parked in a parking strip."""
        if self.rng.random() < 0.5:
            lanes = lanes_near(self.world, self.scene.ego[0, :2], REACH)
            if not lanes:
                return False
            lane = lanes[int(self.rng.integers(len(lanes)))]
            cruise = float(self.rng.uniform(5, 11))
            route = random_route(self.world, lane, self.rng, cruise * self.n * KEYFRAME_DT + 60)
            s_start = float(self.rng.uniform(0, max(1.0, self.world.lanes[lane].path.length - 5)))
            s, v = speed_profile(route.path, s_start, self.n, cruise, [])
            a = self.make(cls, poses_along(route.path, s), v)
            return self.accept([a], a)
        spot = self._near_road_spot()
        if spot is None:
            return False
        xy, yaw, nrm = spot
        side = 1.0 if self.rng.random() < 0.5 else -1.0
        a = self.make(cls, np.zeros((self.n, 3)), parked=True)
        pose = [*(xy + side * (HALF_ROAD - a.wlh[0] / 2 - 0.2) * nrm), yaw + (np.pi if side > 0 else 0.0)]
        a.poses = np.repeat(np.array(pose)[None], self.n, 0)
        return self.accept([a], a)

    def place(self, cls: str, tries: int = TRIES) -> bool:
        for _ in range(tries):
            if cls == "bicycle_rack":
                ok = self.rack()
            elif cls in _WALKERS:
                ok = self.walker(cls)
            elif cls in ("police", "ambulance"):
                ok = self.emergency(cls)
            else:
                ok = self.static(cls)
            if ok:
                return True
        return False


def add_other_categories(scene: Scene, world: World, rng: np.random.Generator,
                         protected: list[int]) -> dict[str, int]:
    """Append the other categories' objects to `scene.agents` (in place); `protected`: the indices of
    the existing annotated agents none may occlude. Returns the instances placed per object kind."""
    placer = _Placer(scene, world, rng, protected)
    wanted = [GUARANTEED[scene.index % len(GUARANTEED)]]
    if scene.index % RACK_SCENES[0] == RACK_SCENES[1]:
        wanted.append("bicycle_rack")
    for cls, rate in RATES.items():
        wanted += [cls] * int(rng.poisson(rate))
    placed: dict[str, int] = {}
    for j, cls in enumerate(wanted):
        if placer.place(cls, TRIES * (5 if j == 0 else 1)):       # the guaranteed kind tries harder
            placed[cls] = placed.get(cls, 0) + 1
    return placed

