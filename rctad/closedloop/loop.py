"""The closed loop: each key frame (0.5 s) the planner plans from what the car's actual pose shows,
the controller executes the plan at 10 Hz until the next key frame, and every 10 Hz step is checked
for a collision; the episode ends at the first collision (as NeuroNCAP's does) or at its duration.

Images (image planners only: the expert, constant velocity and the ego MLP read none, so none are
drawn for them): the scene's ego row k is set to the car's pose and the six cameras rendered by
rctad.synth.render.SceneRenderer (the `rctad synth` renderer and rig), then cropped to the network
input (model_planner.py) and passed through the corruption schedule (rctad.corruptions.schedule,
stream = the episode, frame = the key frame, the previous delivered frame carried as in eval).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rctad.closedloop.episode import PRIMING, Episode
from rctad.closedloop.planners import Observation, past, route_command
from rctad.closedloop.vehicle import STEPS_PER_KEYFRAME, CarState, execute
from rctad.geometry import EGO_BOX
from rctad.synth.collide import footprints, overlaps


@dataclass
class Collision:
    step: int                 # 10 Hz step
    actor: int
    impact_speed: float       # |v_ego - v_actor|, m/s
    ego_speed: float
    xy: tuple


@dataclass
class Trace:
    states: list              # CarState per 10 Hz step driven (step 0 first)
    plans: list = field(default_factory=list)        # (6, 2) per key frame, ego frame
    collision: Collision | None = None
    corrupted: list = field(default_factory=list)    # per key frame: cameras corrupted
    frames: dict = field(default_factory=dict)       # key frame -> the six delivered images (image planners)
    routes: list = field(default_factory=list)       # per key frame: the RCA route of a checkpoint ("" without)


def ego_corners(states: list[CarState]) -> np.ndarray:
    """(N, 4, 2) ego boxes (EGO_BOX, centred center_offset ahead of the rear axle)."""
    poses = np.array([s.pose for s in states])
    c = poses.copy()
    c[:, 0] += EGO_BOX.center_offset * np.cos(poses[:, 2])
    c[:, 1] += EGO_BOX.center_offset * np.sin(poses[:, 2])
    return footprints(c, (EGO_BOX.width, EGO_BOX.length))


def first_collision(ep: Episode, state: CarState, step: int) -> Collision | None:
    """The first actor whose box overlaps the ego's at 10 Hz step `step` (None: none)."""
    if not ep.actors:
        return None
    mine = ego_corners([state])                                           # (1, 4, 2)
    theirs = np.stack([footprints(a.poses[step:step + 1], a.wlh[:2]) for a in ep.actors])   # (A, 1, 4, 2)
    hit = overlaps(theirs, mine)[:, 0]
    if not hit.any():
        return None
    i = int(np.argmax(hit))
    v_ego = state.v * np.array([np.cos(state.yaw), np.sin(state.yaw)])
    rel = float(np.linalg.norm(v_ego - ep.actor_velocity(ep.actors[i], step)))
    return Collision(step, i, rel, state.v, (round(state.x, 3), round(state.y, 3)))


class Cameras:
    """Draws, crops and corrupts the six cameras of the car's pose (module doc)."""

    def __init__(self, ep: Episode, planner, schedule=None):
        from rctad.synth.render import SceneRenderer
        from rctad.synth.texture import build_texture
        self.ep, self.planner, self.schedule = ep, planner, schedule
        self.renderer = SceneRenderer(ep.scene, ep.world, _texture(ep.world, build_texture), planner.hw)
        self.previous = None

    def frame(self, k: int, state: CarState) -> tuple[list, list]:
        from rctad.corruptions.schedule import apply_schedule
        self.ep.scene.ego[k] = state.pose
        images = [self.planner.crop(self.renderer.render(k, c)[0][..., ::-1].copy()) for c in range(6)]
        flags = [False] * 6
        if self.schedule is not None:
            images, flags = apply_schedule(images, self.schedule, self.ep.name, k, self.ep.n_keyframes, self.previous)
        self.previous = images
        return images, list(flags)


_TEXTURES: dict = {}


def _texture(world, build):
    if world.location not in _TEXTURES or _TEXTURES[world.location][0] is not world:
        _TEXTURES.clear()
        _TEXTURES[world.location] = (world, build(world, 0))
    return _TEXTURES[world.location][1]


def drive_episode(ep: Episode, planner, schedule=None) -> Trace:
    """Run one episode in closed loop (module doc); deterministic in the episode and the planner."""
    planner.reset(ep)
    cams = Cameras(ep, planner, schedule) if planner.needs_images else None
    state = ep.log_state(0)
    trace, key_poses = Trace([state]), []
    for k in range(ep.n_keyframes - 1):
        step0 = k * STEPS_PER_KEYFRAME
        hist, mask = past(key_poses, state.pose)
        obs = Observation(k, step0, state, hist, mask, route_command(ep.route.path, state.pose, state.v))
        if cams is not None:
            obs.images, obs.corrupted = cams.frame(k, state)
            trace.frames[k] = obs.images
        trace.corrupted.append(sum(obs.corrupted))
        plan = np.asarray(planner.plan(obs), float).reshape(6, 2)
        trace.plans.append(plan)
        trace.routes.append(str(getattr(planner, "last_reliability", {}).get("route", "")))
        key_poses.append(state.pose)
        nxt = [ep.reference_state(step0 + i + 1) for i in range(STEPS_PER_KEYFRAME)] if k < PRIMING \
            else execute(state, plan)
        for i, s in enumerate(nxt):
            trace.states.append(s)
            trace.collision = first_collision(ep, s, step0 + i + 1)
            if trace.collision is not None:
                return trace
        state = nxt[-1]
    return trace
