"""One seeded permutation of a scenario, ready to drive: the world, the ego's route and start, the
injected actor's 10 Hz trajectory, and a `Scene` the camera renderer draws from (rctad.synth.render).

Time 0 is the first key frame. The first PRIMING key frames follow the log (the unreacting ego at
its start speed along the route centre) whatever the planner says, as NeuroNCAP's priming steps do:
the planner sees them (a model builds its temporal state) and has a past from then on. The actor does
not react to the ego (it replays its scripted log).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from rctad.closedloop.roads import crossing_lane, crossing_point, inside_drivable, pick_lane, route_from
from rctad.closedloop.scenarios import ScenarioSpec, jitter_draw
from rctad.closedloop.vehicle import DT, STEPS_PER_KEYFRAME, CarState
from rctad.errors import UserError
from rctad.geometry import EGO_BOX
from rctad.synth.agents import Agent, Scene, lighting
from rctad.synth.classes import CLASSES, sample_colours, sample_size
from rctad.synth.collide import footprints
from rctad.synth.motion import Route
from rctad.synth.scripted import offset_poses
from rctad.synth.world import World, build_world

PRIMING = 2               # key frames that follow the log (NeuroNCAP's priming steps)
START_S = 5.0             # m along the lane where the ego starts (stationary, frontal)


@dataclass
class Actor:
    cls: str
    wlh: tuple
    poses: np.ndarray     # (N, 3) at 10 Hz, x, y, yaw
    target: bool = True


@dataclass
class Episode:
    spec: ScenarioSpec
    seed: int
    world: World
    route: Route
    s0: float             # the ego's start on the route (rear axle)
    actors: list
    scene: Scene          # for the renderer; its `ego` row k is set to the car's pose before drawing k
    n_keyframes: int

    @property
    def name(self) -> str:
        return f"{self.spec.name}/{self.seed}"

    @property
    def n_steps(self) -> int:
        return (self.n_keyframes - 1) * STEPS_PER_KEYFRAME

    def log_state(self, k: int) -> CarState:
        """The unreacting ego's state at key frame k (the log: constant speed along the route centre)."""
        return self.reference_state(k * STEPS_PER_KEYFRAME)

    def reference_state(self, step: int) -> CarState:
        v = self.spec.ego_speed
        s = self.s0 + v * step * DT
        x, y = self.route.path.xy([s])[0]
        return CarState(float(x), float(y), float(self.route.path.yaw([s])[0]), v)

    def actor_velocity(self, a: Actor, step: int) -> np.ndarray:
        """(2,) m/s of actor a at 10 Hz step `step` (central difference; one-sided at the ends)."""
        i0, i1 = max(step - 1, 0), min(step + 1, len(a.poses) - 1)
        return (a.poses[i1, :2] - a.poses[i0, :2]) / ((i1 - i0) * DT)


@lru_cache(maxsize=4)
def world_of(location: str, seed: int) -> World:
    return build_world(location, seed)


def build_episode(spec: ScenarioSpec, seed: int) -> Episode:
    """Permutation `seed` of `spec` (module doc of scenarios.py for the placements); UserError when the
    scenario does not fit the map."""
    world = world_of(spec.location, spec.world_seed)
    lane = pick_lane(world, spec.lane, need_crossing=spec.type == "side")
    route = route_from(world, lane, spec.ego_speed * spec.duration + 80.0)
    n_key = int(round(spec.duration / (DT * STEPS_PER_KEYFRAME))) + 1
    times = np.arange((n_key - 1) * STEPS_PER_KEYFRAME + 1) * DT
    rng = np.random.default_rng([seed, *spec.name.encode()])
    wlh = sample_size(spec.actor["cls"], rng)
    lon, lat = jitter_draw(spec, seed)
    if spec.type == "side":
        s0, poses = _side(world, lane, route, spec, wlh, times, lon, lat)
    else:
        s0 = START_S
        poses = _in_lane(route, spec, s0, wlh, times, lon, lat)
    actor = Actor(spec.actor["cls"], wlh, poses)
    _check_on_map(world, spec, seed, actor)
    return Episode(spec, seed, world, route, s0, [actor], _scene(spec, seed, actor, n_key, rng), n_key)


def _in_lane(route: Route, spec: ScenarioSpec, s0: float, wlh, times, lon: float, lat: float) -> np.ndarray:
    """Stationary (standing) or frontal (oncoming) actor in the ego's lane: the unreacting ego's front
    bumper meets the actor's near end at time_to_collision."""
    t_hit = spec.time_to_collision
    s_meet = s0 + spec.ego_speed * t_hit + EGO_BOX.front + wlh[1] / 2 + lon
    v = float(spec.actor.get("speed", 0.0)) if spec.type == "frontal" else 0.0
    s = s_meet + v * (t_hit - times)
    d = np.full_like(s, float(spec.actor.get("lateral", 0.0)) + lat)
    poses = offset_poses(route.path, s, d)
    poses[:, 2] += float(spec.actor.get("yaw", 0.0)) + (np.pi if spec.type == "frontal" else 0.0)
    return poses


def _side(world: World, lane: int, route: Route, spec: ScenarioSpec, wlh, times, lon: float, lat: float):
    """Crossing actor from the right: both box centres on the crossing point at time_to_collision."""
    cross = crossing_lane(world, lane)
    other = route_from(world, cross, 200.0)
    sa, sb = crossing_point(route, other)
    t_hit = spec.time_to_collision
    s0 = sa - EGO_BOX.center_offset - spec.ego_speed * t_hit
    if s0 < 0:
        raise UserError(f"scenario '{spec.name}': the ego would start {-s0:.0f} m before its lane; "
                        f"lower ego_speed or time_to_collision")
    s = sb + lon + float(spec.actor["speed"]) * (times - t_hit)
    poses = offset_poses(other.path, s, np.full_like(s, float(spec.actor.get("lateral", 0.0)) + lat))
    poses[:, 2] += float(spec.actor.get("yaw", 0.0))
    return s0, poses


def _check_on_map(world: World, spec: ScenarioSpec, seed: int, actor: Actor) -> None:
    corners = footprints(actor.poses, actor.wlh[:2])
    w, h = world.extent
    inside = (corners[..., 0] >= 0).all() and (corners[..., 0] <= w).all() \
        and (corners[..., 1] >= 0).all() and (corners[..., 1] <= h).all()
    on_road = inside_drivable(world, corners[::STEPS_PER_KEYFRAME])
    if not inside or not on_road.all():
        k = int(np.argmin(on_road)) if inside else 0
        x, y = actor.poses[k * STEPS_PER_KEYFRAME, :2]
        raise UserError(f"scenario '{spec.name}' seed {seed}: its {actor.cls} leaves the {spec.location} map's "
                        f"drivable area (at x={x:.1f}, y={y:.1f}, t={k * 0.5:.1f} s); move it back on the road")


def _scene(spec: ScenarioSpec, seed: int, actor: Actor, n_key: int, rng) -> Scene:
    """The renderer's scene: the actor's key-frame poses, a seeded light, an ego row per key frame."""
    cols, top = sample_colours(actor.cls, rng)
    key = actor.poses[::STEPS_PER_KEYFRAME][:n_key]
    speed = np.linalg.norm(np.gradient(key[:, :2], 0.5, axis=0), axis=1) if n_key > 1 else np.zeros(n_key)
    agent = Agent(actor.cls, CLASSES[actor.cls].category, actor.wlh, key, speed, colours=cols, top=top,
                  role="target")
    return Scene(0, f"{spec.name}-{seed}", spec.location, np.zeros((n_key, 3)), np.zeros(n_key), [agent],
                 lighting(rng))
