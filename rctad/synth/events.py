"""The events of the reacting world: scripted actors placed on the ego's route that it must react to.

Kinds (each a function below, drawn per scene from the seed; `deal_kinds` spreads them so that every
split of two or more scenes holds every kind):
- lead: a vehicle ahead in the ego's lane, slower than the ego, that brakes to a stop, stands for a
  few seconds and moves off again (faster, so it leaves);
- crossing: a pedestrian, child, stroller or cyclist crossing the road in front of the ego, at a
  zebra crossing where the route meets one and mid-block otherwise; it is in the ego's lane when the
  ego would arrive, so the ego yields;
- obstacle: a stopped car, a broken-down truck or a construction site (cones and a barrier) standing
  in the ego's lane; half of them with a vehicle in the next lane passing when the ego arrives, so the
  ego waits behind and passes when the lane is clear (drive.py);
- cut-in: a faster vehicle in the next lane that moves into the ego's lane a few metres ahead of it
  and then slows down;
- pull-out: a vehicle parked in the kerb-side strip that pulls out into the ego's lane ahead of it.
Each builder places its actors relative to the ego's current drive at the event's slot time `t` and
returns `Actor`s; the caller (agents.py) rejects actors that collide and drives the ego again.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rctad.synth.classes import PEDESTRIAN_CATEGORIES, sample_size
from rctad.synth.drive import Driven
from rctad.synth.motion import Route
from rctad.synth.paths import Path2D, concat, straight
from rctad.synth.scripted import follow_speed, merge_offset, offset_poses, steps, stop_and_go
from rctad.synth.world import HALF_ROAD, LANE_W, PARK_W, WALK_W, World

KINDS = ("lead", "crossing", "obstacle", "cut-in", "pull-out")
PER_SCENE = 3
SLOTS = ((2.5, 4.5), (7.0, 9.0), (11.5, 13.5))    # seconds: each event slot's window (the last 3 s of a scene are not scored)
CROSSER_MARGIN = 1.5                                # m beyond the ego's half width: a crosser counts earlier


@dataclass
class Actor:
    cls: str
    category: str
    wlh: tuple
    poses: np.ndarray            # (T, 3)
    speed: np.ndarray            # (T,)
    role: str                    # lead | crosser | obstacle | adjacent | cut-in | pull-out
    event: int                   # the event's number in its scene
    parked: bool = False
    rider: bool = True


@dataclass
class EgoContext:
    world: World
    route: Route
    lane_k: int                  # 0 inner, 1 outer
    driven: Driven
    front: float                 # m from the ego pose to its front bumper
    n_steps: int

    def front_at(self, t: float) -> float:
        """Arc length of the ego's front bumper at time t (s) of its current drive."""
        return float(np.interp(t / 0.5, np.arange(self.n_steps), self.driven.s)) + self.front

    def speed_at(self, t: float) -> float:
        return float(np.interp(t / 0.5, np.arange(self.n_steps), self.driven.v))

    def time_at(self, s_front: float) -> float:
        """First time (s) the ego's front bumper reaches s_front (inf if never)."""
        f = self.driven.s + self.front
        i = int(np.argmax(f >= s_front)) if np.any(f >= s_front) else -1
        if i < 0:
            return np.inf
        if i == 0:
            return 0.0
        return 0.5 * (i - 1 + (s_front - f[i - 1]) / max(f[i] - f[i - 1], 1e-6))

    @property
    def side_offset(self) -> float:
        """Lateral offset (m, left +) from the ego's lane centre to the next lane it may use."""
        return LANE_W if self.lane_k == 1 else -LANE_W

    @property
    def kerb_offset(self) -> float:
        """Lateral offset (negative) of the kerb from the ego's lane centre."""
        return -(HALF_ROAD - (LANE_W / 2 + LANE_W * self.lane_k))


def deal_kinds(scene_names: list[str], splits: dict, rng_seed: int) -> dict[str, list[str]]:
    """{scene name: [kind, ...]}: each split's scenes take the kinds in turn (every kind in every split
    of two or more scenes), the order shuffled by the seed."""
    rng = np.random.default_rng([rng_seed, 7331])
    out = {}
    for split in ("synth_val", "synth_train"):
        deck = list(KINDS)
        rng.shuffle(deck)
        names = [n for n in scene_names if n in splits.get(split, []) and n not in out]
        for j, name in enumerate(names):
            kinds = [deck[(j * PER_SCENE + i) % len(deck)] for i in range(PER_SCENE)]
            kinds = sorted(kinds, key=lambda kind: kind != "lead")       # a lead is there from the start
            if kinds[0] == "pull-out":                                   # not beside the roadside set
                kinds[0], kinds[1] = kinds[1], kinds[0]
            out[name] = kinds
    for name in scene_names:
        out.setdefault(name, list(KINDS[:PER_SCENE]))
    return out


def _times(n: int) -> np.ndarray:
    return np.arange(n) * 0.5


def _extended(path: Path2D, back: float = 150.0) -> tuple[Path2D, float]:
    """The path with a straight run of `back` m prepended (actors that come from behind the route's
    start); returns it and the arc-length shift."""
    yaw = float(path.yaw([0.0])[0])
    start = path.pts[0] - back * np.array([np.cos(yaw), np.sin(yaw)])
    return concat([straight(start, path.pts[0]), path]), back


def lead(ctx: EgoContext, t: float, rng: np.random.Generator, event: int) -> list[Actor]:
    """A slower vehicle ahead in the ego's lane from the start; it stops at about `t`, goes on and
    leaves the ego's lane for the next one 2.5 s after moving off."""
    cls = ("car", "truck", "bus")[int(rng.choice(3, p=[0.7, 0.15, 0.15]))]
    wlh = sample_size(cls, rng)
    cruise = ctx.speed_at(0.0) * float(rng.uniform(0.75, 0.95)) + 0.5
    s0 = ctx.front_at(0.0) + float(rng.uniform(12.0, 25.0)) + wlh[1] / 2
    brake, dwell = float(rng.uniform(1.5, 3.5)), float(rng.uniform(2.0, 6.0))
    target = stop_and_go(cruise, t, brake, dwell, float(rng.uniform(1.3, 1.6)) * cruise + 2.0)
    s, v = follow_speed(ctx.route.path, s0, cruise, target, ctx.n_steps, brake=3.5)
    t_leave = t + cruise / brake + dwell + 2.5
    s_leave = float(np.interp(t_leave, _times(ctx.n_steps), s))
    d, slope = merge_offset(s, s_leave, 20.0, 0.0, ctx.side_offset)
    poses = offset_poses(ctx.route.path, s, d, slope)
    return [Actor(cls, _category(cls), wlh, poses, v, "lead", event)]


def _first_fit(ctx: EgoContext, s: float, before: float, after: float, search: float = 40.0) -> float | None:
    """The first arc length from s to s + search (1 m steps) on a lane with `before` m of it behind and
    `after` m ahead (None if none)."""
    for x in np.arange(s, s + search, 1.0):
        span = ctx.route.span_at(float(x))
        if span is not None and x - span[0] >= before and span[1] - x >= after:
            return float(x)
    return None


def _category(cls: str) -> str:
    from rctad.synth.classes import CLASSES
    return CLASSES[cls].category


def _zebra_near(ctx: EgoContext, s_lo: float, s_hi: float):
    """A zebra crossing whose centre lies on the route between s_lo and s_hi (None if none)."""
    from rctad.synth.frenet import project
    for c in ctx.world.crossings():
        s, l = project(ctx.route.path, c["center"][None])
        if s_lo <= s[0] <= s_hi and abs(l[0]) < HALF_ROAD:
            return c, float(s[0])
    return None


def crossing(ctx: EgoContext, t: float, rng: np.random.Generator, event: int) -> list[Actor]:
    """Someone crossing in front of the ego, inside its lane when it would arrive at time t."""
    s_c = ctx.front_at(t)
    if ctx.route.span_at(s_c) is None and ctx.route.turn_at(s_c) is None:
        return []
    who = rng.random()
    if who < 0.2:
        cls, cat, scale, v = "bicycle", "vehicle.bicycle", 1.0, float(rng.uniform(3.0, 4.5))
    elif who < 0.35:
        cls, cat, scale, v = "stroller", "human.pedestrian.stroller", 1.0, float(rng.uniform(1.0, 1.3))
    else:
        p = np.array([w for _, w, _ in PEDESTRIAN_CATEGORIES])
        i = int(rng.choice(len(p), p=p / p.sum()))
        cls, cat, scale = "pedestrian", PEDESTRIAN_CATEGORIES[i][0], PEDESTRIAN_CATEGORIES[i][2]
        v = float(rng.uniform(1.1, 1.6))
    zebra = _zebra_near(ctx, s_c - 12.0, s_c + 12.0)
    path = ctx.route.path
    if zebra is not None:
        c, s_c = zebra
        p0, p1 = (c["p0"], c["p1"]) if rng.random() < 0.5 else (c["p1"], c["p0"])
    else:
        yaw = float(path.yaw([s_c])[0])
        nrm = np.array([-np.sin(yaw), np.cos(yaw)])
        right, left = ctx.kerb_offset - WALK_W / 2, ctx.kerb_offset + 2 * HALF_ROAD + WALK_W / 2
        a, b = path.xy([s_c])[0] + right * nrm, path.xy([s_c])[0] + left * nrm
        p0, p1 = (a, b) if rng.random() < 0.6 else (b, a)
    from rctad.synth.frenet import project
    _, l0 = project(path, p0[None], reach=40.0)
    length = float(np.linalg.norm(p1 - p0))
    enter = abs(float(l0[0])) - 2.5                       # metres walked before the ego's corridor
    t_in = ctx.time_at(s_c) - float(rng.uniform(0.8, 2.5))
    if not np.isfinite(t_in):
        return []
    t_go = t_in - enter / v
    along = np.clip((_times(ctx.n_steps) - t_go) * v, 0.0, length)
    xy = p0 + along[:, None] * (p1 - p0) / length
    yaw = np.full(ctx.n_steps, float(np.arctan2(*(p1 - p0)[::-1])))
    speed = np.where((along > 0) & (along < length), v, 0.0)
    wlh = sample_size(cls, rng, scale)
    return [Actor(cls, cat, wlh, np.concatenate([xy, yaw[:, None]], 1), speed, "crosser", event,
                  rider=True)]


def obstacle(ctx: EgoContext, t: float, rng: np.random.Generator, event: int) -> list[Actor]:
    """Something standing in the ego's lane ahead of where it is at time t; maybe traffic beside it."""
    s_o = _first_fit(ctx, ctx.front_at(t) + float(rng.uniform(15.0, 30.0)), before=0.0, after=70.0)
    if s_o is None:                                     # room to pass it before the lane ends
        return []
    n, path = ctx.n_steps, ctx.route.path
    kind = rng.random()
    actors = []
    if kind < 0.6:
        cls = "car" if kind < 0.4 else "truck"
        wlh = sample_size(cls, rng)
        d = float(rng.uniform(-0.3, 0.3))
        poses = offset_poses(path, np.full(n, s_o + wlh[1] / 2), np.full(n, d))
        actors.append(Actor(cls, _category(cls), wlh, poses, np.zeros(n), "obstacle", event, parked=False))
    else:
        for j, lat in enumerate((-1.1, 0.0, 1.1)):
            wlh = sample_size("traffic_cone", rng)
            poses = offset_poses(path, np.full(n, s_o + 0.6 * j), np.full(n, lat))
            actors.append(Actor("traffic_cone", _category("traffic_cone"), wlh, poses, np.zeros(n), "obstacle", event))
        wlh = sample_size("barrier", rng)
        poses = offset_poses(path, np.full(n, s_o + 3.0), np.zeros(n))
        poses[:, 2] += np.pi / 2
        actors.append(Actor("barrier", _category("barrier"), wlh, poses, np.zeros(n), "obstacle", event))
    if rng.random() < 0.5:
        actors += _adjacent_traffic(ctx, s_o, rng, event)
    return actors


def _adjacent_traffic(ctx: EgoContext, s_o: float, rng: np.random.Generator, event: int) -> list[Actor]:
    """A vehicle in the next lane that passes the obstacle about when the ego reaches it."""
    t_arr = ctx.time_at(s_o - 12.0)
    if not np.isfinite(t_arr):
        return []
    v = float(rng.uniform(6.0, 9.0))
    wlh = sample_size("car", rng)
    path, shift = _extended(ctx.route.path)
    s_at = s_o + shift + float(rng.uniform(-6.0, 4.0))
    s = s_at + v * (_times(ctx.n_steps) - t_arr)
    poses = offset_poses(path, s, np.full(ctx.n_steps, ctx.side_offset))
    return [Actor("car", _category("car"), wlh, poses, np.full(ctx.n_steps, v), "adjacent", event)]


def cut_in(ctx: EgoContext, t: float, rng: np.random.Generator, event: int) -> list[Actor]:
    """A faster vehicle from the next lane moves in a few metres ahead of the ego at time t, then slows."""
    v_e = ctx.speed_at(t)
    if v_e < 3.0:
        return []
    cls = "car" if rng.random() < 0.85 else "truck"
    wlh = sample_size(cls, rng)
    v_c = v_e + float(rng.uniform(1.0, 2.5))
    path, shift = _extended(ctx.route.path)
    s_m = ctx.front_at(t) + float(rng.uniform(5.0, 10.0)) + wlh[1] / 2 + shift   # centre when it starts to move in
    merge_len = v_c * float(rng.uniform(2.5, 3.5))
    slow = float(rng.uniform(0.4, 0.7)) * v_c
    target = steps((0.0, v_c), (t + merge_len / v_c, slow))
    s, v = follow_speed(path, s_m - v_c * t, v_c, target, ctx.n_steps, brake=2.0)
    if ctx.route.span_at(s_m - shift) is None:
        return []
    d, slope = merge_offset(s, s_m, merge_len, ctx.side_offset, 0.0)
    return [Actor(cls, _category(cls), wlh, offset_poses(path, s, d, slope), v, "cut-in", event)]


def pull_out(ctx: EgoContext, t: float, rng: np.random.Generator, event: int) -> list[Actor]:
    """A vehicle parked at the kerb pulls into the ego's lane ahead of it, entering it at about time t."""
    s_in = _first_fit(ctx, ctx.front_at(t) + float(rng.uniform(6.0, 14.0)), before=25.0, after=15.0)
    if s_in is None:
        return []
    wlh = sample_size("car", rng)
    park = ctx.kerb_offset + PARK_W / 2 + 0.1
    pull_len = 14.0 if ctx.lane_k == 1 else 20.0
    s_park = s_in - pull_len * 0.6
    v_p = float(rng.uniform(4.0, 7.0))
    t_go = max(0.5, ctx.time_at(s_in - 8.0) - float(rng.uniform(2.5, 4.0)))
    s, v = follow_speed(ctx.route.path, s_park, 0.0, steps((0.0, 0.0), (t_go, v_p)), ctx.n_steps, accel=2.0)
    d, slope = merge_offset(s, s_park + 0.5, pull_len, park, 0.0)
    poses = offset_poses(ctx.route.path, s, d, slope)
    return [Actor("car", _category("car"), wlh, poses, v, "pull-out", event, parked=False)]


BUILDERS = {"lead": lead, "crossing": crossing, "obstacle": obstacle, "cut-in": cut_in, "pull-out": pull_out}


def slot_times(slot: int, rng: np.random.Generator, tries: int = 4) -> list[float]:
    """Times to try for an event of `slot`: one drawn in its window, then later and earlier ones."""
    lo, hi = SLOTS[slot % len(SLOTS)]
    t = float(rng.uniform(lo, hi))
    return [t + dt for dt in (0.0, 1.5, -1.5, 3.0)[:tries]]

