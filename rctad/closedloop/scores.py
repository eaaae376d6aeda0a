"""Scores of one closed-loop episode and their summary per scenario type and overall.

* NeuroNCAP score (atonderski/neuro-ncap, docs/evaluation-protocol-overview.md and
  neuro_ncap/components/evaluator.py): 5 without a collision, else 4 * max(0, 1 - v_i / v_r); v_i the
  impact speed, |v_ego - v_actor| at the first collision (with any actor); v_r the reference impact
  speed "had no action been taken". NeuroNCAP's engine takes v_r as |v_ego - v_target| with the ego's
  logged velocity and the target's, 4 s into the scenario (its scenarios put the collision there).
  Ours: the logged (unreacting) ego is simulated and v_r is the relative speed at its first collision
  with the target; where the jittered actor misses the logged ego, the relative speed at the
  scenario's time_to_collision (4 s by default), NeuroNCAP's rule.
* collision: any collision; the episode stops there.
* route_progress: arc length driven along the route over the arc length the log drives in the
  scenario's duration, clipped to [0, 1] (not NAVSIM's EP, which divides by a reference planner's
  progress).
* drivable-area compliance: the share of 10 Hz steps with all four ego-box corners on the drivable
  area (roads.py), and `dac` (NAVSIM-like, {0, 1}): 1 when every step complies.
* lane_keeping: the share of steps with the ego box centre within LANE_TOL (1 m) of the centre line of
  a lane or intersection connector heading within 45 degrees of the ego's (a lane change leaves it
  for a second or so).
* comfort ({0, 1}): nuPlan's / NAVSIM's comfort bounds (longitudinal acceleration in [-4.05, 2.40]
  m/s^2, |lateral acceleration| <= 4.89 m/s^2, |yaw rate| <= 0.95 rad/s, |yaw acceleration| <= 1.93
  rad/s^2, |longitudinal jerk| <= 4.13 m/s^3) on derivatives of the 10 Hz speed and heading smoothed
  by a Savitzky-Golay filter (window SMOOTH_WINDOW = 7 steps, order 2; nuPlan also filters, with its
  own window at its own rate: the bounds are nuPlan's, the filter is ours).
Overall values are the mean over scenario types of the per-type means, as NeuroNCAP averages.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from rctad.closedloop.episode import Episode
from rctad.closedloop.loop import Trace, ego_corners, first_collision
from rctad.closedloop.roads import inside_drivable
from rctad.closedloop.vehicle import DT
from rctad.geometry import EGO_BOX
from rctad.synth.frenet import project

COMFORT = {"lon_accel": (-4.05, 2.40), "lat_accel": (-4.89, 4.89), "yaw_rate": (-0.95, 0.95),
           "yaw_accel": (-1.93, 1.93), "lon_jerk": (-4.13, 4.13)}
LANE_TOL = 1.0
SMOOTH_WINDOW = 7
_LANES: dict = {}


def reference_impact_speed(ep: Episode) -> tuple[float, bool]:
    """v_r (module doc) and whether the logged ego hits the target at all."""
    target = next((i for i, a in enumerate(ep.actors) if a.target), 0)
    for step in range(ep.n_steps + 1):
        hit = first_collision(ep, ep.reference_state(step), step)
        if hit is not None and hit.actor == target:
            return hit.impact_speed, True
    step = min(int(round(ep.spec.time_to_collision / DT)), ep.n_steps)
    s = ep.reference_state(step)
    v_ego = s.v * np.array([np.cos(s.yaw), np.sin(s.yaw)])
    return float(np.linalg.norm(v_ego - ep.actor_velocity(ep.actors[target], step))), False


def ncap_score(impact_speed: float | None, v_ref: float) -> float:
    if impact_speed is None:
        return 5.0
    return 4.0 * max(0.0, 1.0 - impact_speed / v_ref) if v_ref > 0 else 0.0


def comfort_values(trace: Trace) -> dict:
    """Extreme values of the comfort quantities over the episode (module doc)."""
    from scipy.signal import savgol_filter
    v = np.array([s.v for s in trace.states])
    yaw = np.unwrap(np.array([s.yaw for s in trace.states]))
    if len(v) < SMOOTH_WINDOW:
        return {k: 0.0 for k in COMFORT}

    def d(x, order):
        return savgol_filter(x, SMOOTH_WINDOW, 2, deriv=order, delta=DT)
    series = {"lon_accel": d(v, 1), "lat_accel": d(v, 0) * d(yaw, 1), "yaw_rate": d(yaw, 1),
              "yaw_accel": d(yaw, 2), "lon_jerk": d(d(v, 1), 1)}
    return {k: float(x[np.argmax(np.abs(x))]) for k, x in series.items()}


def lane_keeping(ep: Episode, trace: Trace) -> float:
    tree, yaws = _lane_points(ep.world)
    ok = []
    for s in trace.states:
        c = np.array([s.x, s.y]) + EGO_BOX.center_offset * np.array([np.cos(s.yaw), np.sin(s.yaw)])
        near = tree.query_ball_point(c, LANE_TOL)
        ok.append(any(abs(np.angle(np.exp(1j * (yaws[j] - s.yaw)))) < np.pi / 4 for j in near))
    return float(np.mean(ok))


def _lane_points(world):
    if world.location not in _LANES or _LANES[world.location][0] is not world:
        paths = [ln.path for ln in world.lanes] + [c.path for c in world.connectors]
        pts = [p.xy(np.arange(0.0, p.length, 0.5)) for p in paths]
        yaws = [p.yaw(np.arange(0.0, p.length, 0.5)) for p in paths]
        _LANES[world.location] = (world, cKDTree(np.concatenate(pts)), np.concatenate(yaws))
    return _LANES[world.location][1:]


def episode_scores(ep: Episode, trace: Trace) -> dict:
    """The per-episode row of episodes.jsonl (module doc)."""
    v_ref, ref_hits = reference_impact_speed(ep)
    hit = trace.collision
    path = ep.route.path
    s_end = float(project(path, trace.states[-1].pose[None, :2], reach=1e9)[0][0])
    progress = (s_end - ep.s0) / (ep.spec.ego_speed * ep.spec.duration)
    inside = inside_drivable(ep.world, ego_corners(trace.states))
    comfort = comfort_values(trace)
    return {
        "scenario": ep.spec.name, "type": ep.spec.type, "seed": ep.seed,
        "ncap_score": round(ncap_score(hit.impact_speed if hit else None, v_ref), 4),
        "collision": hit is not None, "impact_speed": round(hit.impact_speed, 4) if hit else None,
        "collision_time_s": round(hit.step * DT, 2) if hit else None,
        "collision_actor": ep.actors[hit.actor].cls if hit else None,
        "reference_impact_speed": round(v_ref, 4), "reference_collides": ref_hits,
        "route_progress": round(float(np.clip(progress, 0.0, 1.0)), 4),
        "drivable_area_share": round(float(inside.mean()), 4), "dac": bool(inside.all()),
        "lane_keeping": round(lane_keeping(ep, trace), 4),
        "comfort": all(lo <= comfort[k] <= hi for k, (lo, hi) in COMFORT.items()),
        "comfort_extremes": {k: round(v, 3) for k, v in comfort.items()},
        "final_speed": round(trace.states[-1].v, 3), "simulated_s": round((len(trace.states) - 1) * DT, 2),
        "corrupted_cameras": int(sum(trace.corrupted)),
        "rca_routes": {r: trace.routes.count(r) for r in sorted(set(trace.routes)) if r},
    }


METRICS = ("ncap_score", "collision", "route_progress", "drivable_area_share", "dac", "lane_keeping", "comfort")


def summarize(rows: list[dict]) -> dict:
    """Per type: means of METRICS (booleans as rates) over its episodes; overall: mean of the types."""
    by_type: dict[str, dict] = {}
    for t in sorted({r["type"] for r in rows}):
        mine = [r for r in rows if r["type"] == t]
        by_type[t] = {"episodes": len(mine), **{_name(m): round(float(np.mean([float(r[m]) for r in mine])), 4)
                                               for m in METRICS}}
    overall = {"episodes": len(rows), **{_name(m): round(float(np.mean([v[_name(m)] for v in by_type.values()])), 4)
                                         for m in METRICS}}
    return {"per_type": by_type, "overall": overall}


def _name(metric: str) -> str:
    return {"collision": "collision_rate", "dac": "dac_rate", "comfort": "comfort_rate"}.get(metric, metric)
