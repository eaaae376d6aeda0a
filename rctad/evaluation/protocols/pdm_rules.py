"""The rules of NAVSIM v1.1's PDM score on simulated ego states, one function each, after
autonomousvision/navsim tag v1.1 `pdm_planner/scoring/pdm_scorer.py` (PDMScorer), `pdm_scorer_utils.py`
(get_collision_type) and the nuPlan helpers they call (is_agent_ahead 30 deg, is_agent_behind 150 deg,
is_track_stopped 0.05 m/s). Everything is in the current ego frame (x forward, rear axle at the origin).

A proposal batch is (P, N + 1, 11) states (rctad.evaluation.protocols.pdm_sim); the world of one frame
(`World`) holds the agents' footprints at every 0.1 s step and the map polygons. What NAVSIM has and a
nuScenes-format frame lacks (traffic lights, the route's lanes for driving-direction compliance, which
has weight 0 in v1.1's PDMS) is left out: docs/protocols.md, "pdm-open".
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon

from rctad.evaluation.protocols.pdm_sim import HEADING, VX, VY, X, Y

EGO_HALF_LENGTH, EGO_HALF_WIDTH = 4.084 / 2, 1.85 / 2
REAR_AXLE_TO_CENTER = 0.5 + 0.943     # the box centre on the nuScenes ego (rctad.evaluation.planning)
FL, RL, RR, FR, CENTER = range(5)     # BBCoordsIndex
STATIC_COLLISION_SCORE = 0.5          # at-fault collision with a non-agent object
TRACK_STOPPED_SPEED = 5e-2            # is_track_stopped / get_collision_type [m/s]
TTC_STOPPED_SPEED = 5e-3              # PDMScorerConfig.stopped_speed_threshold [m/s]
TTC_STEPS = (0, 3, 6, 9)              # np.arange(0, 10, 3): projections 0 .. 0.9 s ahead
PROGRESS_THRESHOLD = 5.0              # PDMScorerConfig.progress_distance_threshold [m]
AHEAD_DEG, BEHIND_DEG = 30.0, 150.0
WEIGHTS = {"EP": 5.0, "TTC": 5.0, "C": 2.0}


@dataclass
class Track:
    """One annotated object as first seen (NAVSIM keeps the first-seen object for its type, speed, heading)."""

    is_agent: bool              # nuPlan AGENT_TYPES (vehicle, pedestrian, bicycle); else a static object
    speed: float                # [m/s] first-seen speed
    heading: float              # [rad] first-seen heading, ego frame


@dataclass
class World:
    """One frame's surroundings: per 0.1 s step the footprints present, the tracks, the map polygons."""

    tokens: list[list[str]]                 # [step][k] instance tokens
    polygons: list[list[Polygon]]           # [step][k] footprints, ego frame
    tracks: dict[str, Track]
    drivable: list[Polygon] = field(default_factory=list)     # drivable area / road segments / lanes
    lanes: list[Polygon] = field(default_factory=list)        # lanes and lane connectors
    intersections: list[Polygon] = field(default_factory=list)
    _trees: dict = field(default_factory=dict, repr=False)

    def hits(self, t: int, geom) -> list[int]:
        """Indices (ascending) of the footprints at step t that intersect `geom` (an STRtree query, as
        NAVSIM's PDMOccupancyMap)."""
        if t not in self._trees:
            self._trees[t] = shapely.STRtree(self.polygons[t])
        return sorted(int(i) for i in self._trees[t].query(geom, predicate="intersects"))


def ego_coords(states: np.ndarray) -> np.ndarray:
    """(P, T, 11) rear-axle states -> (P, T, 5, 2) corners FL, RL, RR, FR and the centre
    (state_array_to_coords_array)."""
    h = states[..., HEADING]
    fwd = np.stack([np.cos(h), np.sin(h)], axis=-1)
    left = np.stack([-np.sin(h), np.cos(h)], axis=-1)
    centre = states[..., [X, Y]] + REAR_AXLE_TO_CENTER * fwd
    out = np.empty(states.shape[:2] + (5, 2))
    for idx, (lon, lat) in ((FL, (1, 1)), (RL, (-1, 1)), (RR, (-1, -1)), (FR, (1, -1))):
        out[..., idx, :] = centre + lon * EGO_HALF_LENGTH * fwd + lat * EGO_HALF_WIDTH * left
    out[..., CENTER, :] = centre
    return out


def polygons_of(coords: np.ndarray) -> np.ndarray:
    """(..., 5, 2) box coordinates -> (...) polygons, the ring closed at FL (coords_array_to_polygon_array)."""
    ring = coords.copy()
    ring[..., CENTER, :] = ring[..., FL, :]
    return shapely.polygons(ring)


def _inside(polys: list[Polygon], pts: np.ndarray) -> np.ndarray:
    """(..., 2) points -> (len(polys), ...) bool, strictly inside (shapely contains, as NAVSIM)."""
    flat = pts.reshape(-1, 2)
    out = np.zeros((len(polys), len(flat)), dtype=bool)
    for i, p in enumerate(polys):
        out[i] = shapely.contains_xy(p, flat[:, 0], flat[:, 1])
    return out.reshape((len(polys),) + pts.shape[:-1])


def ego_areas(coords: np.ndarray, world: World) -> tuple[np.ndarray, np.ndarray]:
    """(P, T, 5, 2) -> (multiple_lanes, non_drivable), each (P, T) bool (PDMScorer._calculate_ego_area):
    non-drivable when some corner lies in no drivable polygon; in multiple lanes when corners lie in more
    than one lane polygon and no lane polygon holds all four."""
    corners = coords[..., :4, :]
    drivable = _inside(world.drivable, corners)  # (D, P, T, 4)
    non_drivable = drivable.any(axis=0).sum(axis=-1) < 4 if len(world.drivable) else np.ones(coords.shape[:2], bool)
    lanes = _inside(world.lanes, corners)  # (L, P, T, 4)
    if not len(world.lanes):
        return np.zeros(coords.shape[:2], bool), non_drivable
    per_lane = lanes.sum(axis=-1)  # (L, P, T)
    multiple = ((per_lane > 0).sum(axis=0) > 1) & np.all(per_lane != 4, axis=0)
    return multiple, non_drivable


def relative_angle(ego_xy, ego_heading: float, other_xy) -> float:
    """Angle between the ego's heading and the direction to another position (get_agent_relative_angle)."""
    v = np.asarray(other_xy, float) - np.asarray(ego_xy, float)
    return float(np.arccos(np.dot([np.cos(ego_heading), np.sin(ego_heading)], v / np.linalg.norm(v))))


def collision_type(state: np.ndarray, ego_poly: Polygon, track: Track, track_poly: Polygon) -> str:
    """nuPlan's collision classes (get_collision_type): stopped_ego, stopped_track, active_rear,
    active_front (the track meets the ego's front edge FL-FR), active_lateral."""
    if np.hypot(state[VX], state[VY]) <= TRACK_STOPPED_SPEED:
        return "stopped_ego"
    if not track.is_agent or track.speed <= TRACK_STOPPED_SPEED:
        return "stopped_track"
    c = track_poly.centroid
    if relative_angle(state[[X, Y]], state[HEADING], (c.x, c.y)) > np.deg2rad(BEHIND_DEG):
        return "active_rear"
    ring = ego_poly.exterior.coords
    if LineString([ring[FL], ring[FR]]).intersects(track_poly):
        return "active_front"
    return "active_lateral"


def no_at_fault_collision(states: np.ndarray, coords: np.ndarray, areas, world: World) -> np.ndarray:
    """(P,) NC in {0, 0.5, 1} (PDMScorer._calculate_no_at_fault_collision): a collision is at fault when
    it hits a stopped track or with the ego's front, or is lateral while the ego straddles lanes or leaves
    the drivable area; 0 for an agent, 0.5 for a static object. A track hit not at fault is ignored
    afterwards."""
    multiple, non_drivable = areas
    polys = polygons_of(coords)
    score = np.ones(len(states))
    for p in range(len(states)):
        ignored: set[str] = set()
        for t in range(states.shape[1]):
            for i in world.hits(t, polys[p, t]):
                token, poly = world.tokens[t][i], world.polygons[t][i]
                if token in ignored:
                    continue
                track = world.tracks[token]
                kind = collision_type(states[p, t], polys[p, t], track, poly)
                lateral_at_fault = kind == "active_lateral" and (multiple[p, t] or non_drivable[p, t])
                if kind in ("active_front", "stopped_track") or lateral_at_fault:
                    score[p] = min(score[p], 0.0 if track.is_agent else STATIC_COLLISION_SCORE)
                else:
                    ignored.add(token)
    return score


def drivable_area_compliance(areas) -> np.ndarray:
    """(P,) DAC: 0 when any corner leaves the drivable area at any step (_calculate_drivable_area_compliance)."""
    return (~areas[1].any(axis=-1)).astype(float)


def time_to_collision(states: np.ndarray, coords: np.ndarray, areas, world: World, dt: float) -> np.ndarray:
    """(P,) TTC in {0, 1} (PDMScorer._calculate_ttc): the ego box, moved on at its current speed and
    heading by 0, 0.3, 0.6, 0.9 s, meets a track at that future step while moving (>= 5e-3 m/s), the track
    lying ahead (within 30 deg), or not behind (150 deg) while the ego straddles lanes, is off the
    drivable area or its rear axle is in an intersection. A track met otherwise is ignored afterwards."""
    multiple, non_drivable = areas
    speed = np.hypot(states[..., VX], states[..., VY])  # (P, T)
    h = states[..., HEADING]
    dxy = np.stack([np.cos(h), np.sin(h)], axis=-1) * speed[..., None]  # (P, T, 2)
    score = np.ones(len(states))
    for p in range(len(states)):
        ignored: set[str] = set()
        for t in range(states.shape[1]):
            if speed[p, t] < TTC_STOPPED_SPEED:
                continue
            rear = states[p, t, [X, Y]]
            in_junction = any(poly.contains(Point(*rear)) for poly in world.intersections)
            for k in TTC_STEPS:
                ego = polygons_of(coords[p, t] + dxy[p, t] * (k * dt))
                for i in world.hits(t + k, ego):
                    token, poly = world.tokens[t + k][i], world.polygons[t + k][i]
                    if token in ignored:
                        continue
                    c = poly.centroid
                    angle = relative_angle(rear, h[p, t], (c.x, c.y))
                    risky = multiple[p, t] or non_drivable[p, t] or in_junction
                    if angle < np.deg2rad(AHEAD_DEG) or (risky and not angle > np.deg2rad(BEHIND_DEG)):
                        score[p] = 0.0
                    else:
                        ignored.add(token)
    return score


def raw_progress(coords: np.ndarray, centerline: LineString) -> np.ndarray:
    """(P,) metres the box centre advances along the centreline, first to last step, clipped at 0
    (PDMScorer._calculate_progress)."""
    start = shapely.line_locate_point(centerline, shapely.points(coords[:, 0, CENTER]))
    end = shapely.line_locate_point(centerline, shapely.points(coords[:, -1, CENTER]))
    return np.clip(end - start, 0.0, None)


def ego_progress(raw: np.ndarray, multiplier: np.ndarray) -> np.ndarray:
    """(P,) EP (PDMScorer._aggregate_scores): progress x NC x DAC over the batch's largest such progress;
    when that is at most 5 m, 1 for every proposal whose NC x DAC is not 0."""
    masked = raw * multiplier
    best = masked.max()
    if best > PROGRESS_THRESHOLD:
        return masked / best
    return np.where(multiplier == 0.0, 0.0, 1.0)


def pdm_score(nc, dac, ttc, ep, comfort) -> np.ndarray:
    """PDMS = NC x DAC x (5 TTC + 5 EP + 2 C) / 12 (v1.1 weights; driving direction weighs 0)."""
    weighted = WEIGHTS["TTC"] * ttc + WEIGHTS["EP"] * ep + WEIGHTS["C"] * comfort
    return nc * dac * weighted / sum(WEIGHTS.values())
