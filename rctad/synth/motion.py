"""Routes along the lane graph and speed profiles along them (the ego and every moving vehicle).

A route is a chain lane -> connector -> lane ... joined into one `Path2D`. A speed profile follows
the route at a cruise speed, slows for curvature (lateral acceleration <= 2 m/s^2), brakes (2.5
m/s^2) to optional stops at lane ends (waiting for `dwell` seconds), and accelerates at 1.5 m/s^2:
the unreacting motion of the other categories' vehicles (others.py). The ego and the traffic react
to what is ahead (drive.py).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rctad.synth.paths import Path2D, concat
from rctad.synth.world import World

KEYFRAME_DT = 0.5          # 2 Hz key frames
A_LAT, BRAKE, ACCEL = 2.0, 2.5, 1.5


@dataclass
class Route:
    path: Path2D
    lane_ends: list          # arc lengths where a lane ends (stop candidates)
    turns: list              # (arc length at the connector start, "straight" | "left" | "right")
    spans: list              # (arc length start, end, lane index) of each lane along the route

    def span_at(self, s: float) -> tuple[float, float, int] | None:
        """The lane span holding arc length s (None: on a connector)."""
        return next((sp for sp in self.spans if sp[0] <= s <= sp[1]), None)

    def turn_at(self, s: float) -> str | None:
        """The movement of the connector holding arc length s (None: on a lane)."""
        for (start, kind), nxt in zip(self.turns, self.spans[1:]):
            if start <= s < nxt[0]:
                return kind
        return None


def random_route(world: World, lane: int, rng: np.random.Generator, length: float,
                 first_turn: str | None = None) -> Route:
    """Follow the lane graph from the start of `lane` for at least `length` metres."""
    parts = [world.lanes[lane].path]
    total = parts[0].length
    ends, turns, spans = [total], [], [(0.0, total, lane)]
    while total < length:
        options = world.successors[lane]
        if first_turn is not None and not turns:
            options = [c for c in options if world.connectors[c].turn == first_turn] or options
        conn = world.connectors[options[int(rng.integers(len(options)))]]
        turns.append((total, conn.turn))
        lane = conn.lane_out
        parts += [conn.path, world.lanes[lane].path]
        start = total + conn.path.length
        total = start + world.lanes[lane].path.length
        ends.append(total)
        spans.append((start, total, lane))
    return Route(concat(parts), ends, turns, spans)


def speed_profile(path: Path2D, s_start: float, n_steps: int, cruise: float,
                  stops: list[tuple[float, float]] = ()) -> tuple[np.ndarray, np.ndarray]:
    """Arc length (T,) and speed (T,) at the key frames t = 0, 0.5, ... along `path`.

    stops: (arc length, dwell seconds) pairs. The vehicle starts at speed min(cruise, curve limit).
    """
    ds = 0.5
    s = np.arange(s_start, path.length, ds)
    if len(s) < 2:
        return np.full(n_steps, s_start), np.zeros(n_steps)
    v_lim = np.minimum(cruise, np.sqrt(A_LAT / np.maximum(path.curvature(s), 1e-4)))
    stop_idx = {}
    for s_stop, dwell in stops:
        i = int(round((s_stop - s_start) / ds))
        if 0 < i < len(s):
            v_lim[i] = 0.0
            stop_idx[i] = dwell
    v = v_lim.copy()
    for i in range(len(s) - 2, -1, -1):                       # braking feasibility
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * BRAKE * ds))
    for i in range(len(s) - 1):                               # acceleration limit
        v[i + 1] = min(v[i + 1], np.sqrt(v[i] ** 2 + 2 * ACCEL * ds))
    dt = ds / np.maximum((v[:-1] + v[1:]) / 2, 0.05)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    ts, ss, vs = [], [], []
    for i in range(len(s)):
        ts.append(t[i] + sum(d for j, d in stop_idx.items() if j < i))
        ss.append(s[i])
        vs.append(v[i])
        if i in stop_idx:
            ts.append(ts[-1] + stop_idx[i])
            ss.append(s[i])
            vs.append(0.0)
    times = np.arange(n_steps) * KEYFRAME_DT
    return np.interp(times, ts, ss), np.interp(times, ts, vs)


def poses_along(path: Path2D, s: np.ndarray) -> np.ndarray:
    """(T,) arc lengths -> (T, 3) x, y, yaw."""
    xy = path.xy(s)
    return np.concatenate([xy, path.yaw(s)[:, None]], axis=1)


def lanes_near(world: World, xy, radius: float) -> list[int]:
    return [i for i, ln in enumerate(world.lanes) if np.linalg.norm(ln.path.xy(ln.path.length / 2) - xy) < radius]


def ego_route(world: World, scene_index: int, n_steps: int, rng: np.random.Generator):
    """The ego's route, start and cruise speed (its speed comes from driving it: ego.py).

    The first intersection movement alternates left / right with the scene index, so that both turn
    commands occur in every set of two or more scenes; straight driving fills the rest.
    Returns (route, lane index, s0, cruise).
    """
    turn = "left" if scene_index % 2 == 0 else "right"
    k = 0 if turn == "left" else 1
    cands = [i for i, ln in enumerate(world.lanes)
             if ln.k == k and ln.path.length >= 60
             and any(world.connectors[c].turn == turn for c in world.successors[i])]
    lane = cands[int(rng.integers(len(cands)))]
    cruise = float(rng.uniform(6.5, 10.0))
    route = random_route(world, lane, rng, cruise * n_steps * KEYFRAME_DT + 80, first_turn=turn)
    s0 = float(rng.uniform(0.0, 8.0))
    return route, lane, s0, cruise


def command_of(ego: np.ndarray, k: int, horizon: int = 6, threshold: float = 2.0) -> int | None:
    """Driving command at key frame k from the GT ego poses (T, 3) (metrics.md rule).

    Lateral offset y of the pose `horizon` steps ahead in the current ego frame (y left):
    y <= -threshold -> 0 turn right, y >= threshold -> 1 turn left, else 2 go straight.
    None when the scene ends before the horizon.
    """
    if k + horizon >= len(ego):
        return None
    x, y, yaw = ego[k]
    d = ego[k + horizon, :2] - np.array([x, y])
    lateral = -np.sin(yaw) * d[0] + np.cos(yaw) * d[1]
    return 0 if lateral <= -threshold else (1 if lateral >= threshold else 2)
