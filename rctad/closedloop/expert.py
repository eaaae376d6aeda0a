"""The expert: the synthetic world's own reacting driver (rctad.synth.drive, IDM with the world's
parameters) planning from the car's actual state each key frame, with privileged knowledge of the
other actors' logged futures, plus one evasive rule of its own.

Each key frame:
1. every actor becomes an `Obstacle` on the route (its footprint's arc-length / lateral bounds,
   rctad.synth.frenet), swept over the next SWEEP_S seconds (the union of its bounds from now to then),
   so a crossing actor counts from the moment it will be in the lane within SWEEP_S; a moving actor
   (neither standing nor oncoming) gets the world's crosser margin (1.5 m beyond the ego's half width);
2. evasion (not part of the world's driver, which only passes standing obstacles): when the nearest
   actor ahead in the current lane within EVADE_RANGE is standing (< 0.3 m/s) or oncoming (its velocity
   against the route heading below -1 m/s), and the neighbouring lane of the same direction is clear of
   every actor from 10 m behind to EVADE_RANGE ahead over the next 6 s, the target lane becomes that
   lane (and stays so);
3. the world's driver (`drive`, 7 key frames, no lane changes of its own) drives the route with the
   obstacles taken relative to the target lane: its arc lengths s_1..s_6 are the plan's progress;
   the lateral offset moves from the car's current offset to the target lane's with a smoothstep over
   LANE_CHANGE metres of arc length.
The plan (6, 2) is those points in the car's current ego frame.
"""
from __future__ import annotations

import numpy as np

from rctad.closedloop.vehicle import STEPS_PER_KEYFRAME, to_frame
from rctad.geometry import EGO_BOX
from rctad.synth.drive import Obstacle, Vehicle, drive
from rctad.synth.events import CROSSER_MARGIN
from rctad.synth.frenet import footprint_bounds, project
from rctad.synth.scripted import offset_poses, smoothstep
from rctad.synth.world import LANE_W

SWEEP_S = 2.0
EVADE_RANGE = 50.0
LANE_CHANGE = 15.0
HORIZON = 13              # key frames of obstacle bounds handed to the driver (6 s of look-ahead)


class ExpertPlanner:
    name = "expert"
    needs_images = False
    inputs = "privileged: the route and every actor's logged future (the world's own driver, IDM)"

    def __init__(self, evade: bool = True):
        self.evade = evade                                     # False: the world's driver alone (it stops)

    def reset(self, episode) -> None:
        self.ep = episode
        self.target_d = 0.0
        lane = episode.world.lanes[episode.route.spans[0][2]]
        self.side = LANE_W if lane.k == 1 else -LANE_W       # inner lane: the outer one is to the right

    def plan(self, obs) -> np.ndarray:
        ep, state = self.ep, obs.state
        path = ep.route.path
        s_now, d_now = (float(v[0]) for v in project(path, state.pose[None, :2], reach=1e9))
        bounds, speeds, kinds = self._obstacles(obs.step)
        if self.evade and self.target_d == 0.0 and self._should_evade(bounds, kinds, s_now, d_now):
            self.target_d = self.side
        obstacles = [Obstacle(i, self._relative(b), v, CROSSER_MARGIN if kind == "moving" else 0.3)
                     for i, (b, v, kind) in enumerate(zip(bounds, speeds, kinds))]
        car = Vehicle(path, s_now, state.v, ep.spec.ego_speed, front=EGO_BOX.front, back=EGO_BOX.back,
                      half_width=EGO_BOX.width / 2)
        s = drive(car, obstacles, 7).s[1:]
        d = d_now + (self.target_d - d_now) * smoothstep((s - s_now) / LANE_CHANGE)
        return to_frame(offset_poses(path, s, d)[:, :2], state.pose)

    def _relative(self, b: np.ndarray) -> np.ndarray:
        out = b.copy()
        out[:, 2:] -= self.target_d
        return out

    def _obstacles(self, step: int):
        """Per actor: swept bounds (HORIZON, 4) on the route, speed along it (HORIZON,), its kind."""
        ep = self.ep
        sweep = int(round(SWEEP_S / 0.5))
        out_b, out_v, kinds = [], [], []
        for a in ep.actors:
            s_a = project(ep.route.path, a.poses[step:step + 1, :2], reach=1e9)[0]
            heading = float(ep.route.path.yaw(s_a)[0])
            idx = np.minimum(step + np.arange(HORIZON + sweep) * STEPS_PER_KEYFRAME, len(a.poses) - 1)
            b = footprint_bounds(ep.route.path, a.poses[idx], a.wlh[:2])
            swept = np.stack([_union(b[i:i + sweep + 1]) for i in range(HORIZON)])
            mid = np.where(np.isfinite(b[:, 0] + b[:, 1]), (b[:, 0] + b[:, 1]) / 2, 0.0)
            out_b.append(swept)
            out_v.append(np.gradient(mid, 0.5)[:HORIZON])
            vel = ep.actor_velocity(a, step)
            along = float(vel @ np.array([np.cos(heading), np.sin(heading)]))
            kinds.append("standing" if np.linalg.norm(vel) < 0.3 else "oncoming" if along < -1.0 else "moving")
        return out_b, out_v, kinds

    def _should_evade(self, bounds, kinds, s_now: float, d_now: float) -> bool:
        half = EGO_BOX.width / 2 + 0.3
        ahead = [(b[0, 0], kind) for b, kind in zip(bounds, kinds)
                 if b[0, 3] > d_now - half and b[0, 2] < d_now + half and s_now < b[0, 0] < s_now + EVADE_RANGE]
        if not ahead or min(ahead)[1] == "moving":
            return False
        lo, hi = s_now - 10.0, s_now + EVADE_RANGE
        for b in bounds:
            lat = (b[:, 3] > self.side - half) & (b[:, 2] < self.side + half)
            lon = (b[:, 1] > lo) & (b[:, 0] < hi)
            if np.any(lat & lon):
                return False
        return True


def _union(b: np.ndarray) -> np.ndarray:
    """Bounds (W, 4) -> (4,): the smallest box holding every finite row (all +-inf when none is)."""
    finite = np.isfinite(b).all(axis=1)
    if not finite.any():
        return np.array([np.inf, np.inf, np.inf, np.inf])
    f = b[finite]
    return np.array([f[:, 0].min(), f[:, 1].max(), f[:, 2].min(), f[:, 3].max()])
