"""The ego's episode in its scene: its events placed one slot after another, each against the drive
that the earlier ones produced, and the ego driven again through all of them.

An event's actors are kept only when they fit (no overlap with anything already placed) and when the
ego, driving through everything placed so far, touches none of them; otherwise the event is dropped
and the log says so (`EpisodeLog`). The rule never lets the ego drive through anybody: a test checks
it over the whole default set.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rctad.synth.collide import footprints, overlaps
from rctad.synth.drive import Driven, Vehicle, drive
from rctad.synth.ego import drive_ego, ego_poses, ego_rects
from rctad.synth.events import BUILDERS, Actor, EgoContext, slot_times
from rctad.synth.motion import Route
from rctad.synth.world import World


@dataclass
class EpisodeLog:
    drawn: list = field(default_factory=list)       # [(slot, kind, "placed" | why not)]


@dataclass
class Episode:
    driven: Driven
    poses: np.ndarray                               # (T, 3) the ego
    actors: list                                    # [Actor] accepted, in order
    log: EpisodeLog


def _rects(actor: Actor) -> np.ndarray:
    return footprints(actor.poses, actor.wlh[:2], 0.15)


def _ego_touches(poses: np.ndarray, rects: list[np.ndarray]) -> bool:
    if not rects:
        return False
    return bool(overlaps(np.stack(rects), ego_rects(poses, 0.1)).any())


def play(world: World, car: Vehicle, route: Route, lane_k: int, kinds: list[str], occupied: np.ndarray,
         first_index: int, n: int, rng: np.random.Generator) -> Episode:
    """Place the scene's events (module doc). occupied: (K, T, 4, 2) footprints already in the scene
    (the roadside set); first_index: the agent index the first accepted actor will get."""
    from rctad.geometry import EGO_BOX
    driven, actors, log = drive(car, [], n), [], EpisodeLog()
    fixed = list(occupied)
    for slot, kind in enumerate(kinds):
        ctx = EgoContext(world, route, lane_k, driven, EGO_BOX.front, n)
        outcome = "no room on the route"
        for t in slot_times(slot, rng):
            new = BUILDERS[kind](ctx, t, rng, slot)
            outcome = _try(world, car, route, fixed, actors, new, first_index, n) if new else outcome
            if isinstance(outcome, Driven):
                actors, driven = actors + new, outcome
                break
        log.drawn.append((slot, kind, "placed" if isinstance(outcome, Driven) else outcome))
    return Episode(driven, ego_poses(route, driven), actors, log)


def _try(world, car, route, fixed, actors, new, first_index, n) -> Driven | str:
    """The ego's drive with `new` actors added, or why they cannot be added."""
    placed = fixed + [_rects(a) for a in actors]
    if placed and any(overlaps(np.stack(placed), _rects(a)).any() for a in new):
        return "overlaps an earlier actor"
    trial = drive_ego(world, car, route, actors + new, first_index, n)
    if _ego_touches(ego_poses(route, trial), fixed + [_rects(a) for a in actors + new]):
        return "the ego could not avoid it"
    return trial
