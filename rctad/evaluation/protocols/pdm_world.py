"""What the pdm-open protocol scores a frame against, built from a nuScenes-format dataroot the way NAVSIM
v1.1 builds its metric cache (`navsim/planning/metric_caching/metric_cache_processor.py`,
_interpolate_gt_observation; `metric_caching_utils.StateInterpolator`):

* agents: every annotation of the current and the next key frames (any category), non-reactive, their
  centre, heading and velocity sampled at 2 Hz (the key frames, 0.5 s apart nominally, as NAVSIM
  samples its logs) and linearly interpolated to 10 Hz; outside its first and last annotation an
  object is absent, except an object annotated once, which stays at every step (NAVSIM's rule).
  Velocity: the devkit's finite difference of the instance's neighbouring annotations (nuScenes boxes
  carry none); an object's type, speed and heading are those of its first annotation.
* map: the drivable polygons (drivable_area, road_segment, lane, lane_connector), the lanes (lane,
  lane_connector) and the intersections (road segments flagged is_intersection) around the ego, from
  the map expansion through the devkit (rctad.data.maps), in the current ego frame.
* the initial ego state from the poses: longitudinal speed and acceleration by central differences of
  the key-frame positions (one-sided at a scene's ends); steering angle and yaw rate zero.
"""
from __future__ import annotations

import numpy as np

from rctad.data.records import SampleRecord
from rctad.evaluation.protocols.pdm_rules import Track, World, polygons_of
from rctad.evaluation.protocols.pdm_sim import AX, DT, STATE_SIZE, VX
from rctad.evaluation.protocols.scene import Annotation, ProtocolScene
from rctad.geometry import invert_transform

KEY_DT = 0.5                   # nominal key-frame spacing [s]
MAP_HALF = 80.0                # map patch half size around the ego [m]
AGENT_PREFIXES = ("vehicle.", "human.", "animal")  # nuPlan AGENT_TYPES: vehicles, pedestrians, bicycles


def is_agent(category: str) -> bool:
    """nuScenes category -> nuPlan agent (vehicle / pedestrian / bicycle) or static object (0.5 rule)."""
    return category.startswith(AGENT_PREFIXES)


def _to_ego(ann: Annotation, global_to_ego: np.ndarray) -> tuple[np.ndarray, float]:
    xy = global_to_ego[:2, :3] @ ann.center + global_to_ego[:2, 3]
    yaw = ann.yaw + np.arctan2(global_to_ego[1, 0], global_to_ego[0, 0])
    return xy, float(np.arctan2(np.sin(yaw), np.cos(yaw)))


def _instance_states(scene: ProtocolScene, k: int, key_steps: int, g2e: np.ndarray) -> dict:
    """instance -> list of (time, x, y, heading, vx, vy, length, width, category) over key frames k..k+key_steps."""
    out: dict[str, list] = {}
    for j in range(key_steps + 1):
        sample = scene.future(k, j)
        if sample is None:
            break
        for a in sample.annotations:
            xy, yaw = _to_ego(a, g2e)
            v = _velocity(scene, k + j, a.instance, g2e)
            out.setdefault(a.instance, []).append((j * KEY_DT, xy[0], xy[1], yaw, v[0], v[1], a.wlh[1], a.wlh[0],
                                                   a.category))
    return out


def _velocity(scene: ProtocolScene, j: int, instance: str, g2e: np.ndarray) -> np.ndarray:
    """(2,) ego-frame velocity of an instance at key frame j: (next - previous) / elapsed, one-sided at the
    ends of its track, zero when annotated once (the devkit's box_velocity on nominal times)."""
    prev, nxt = scene.future(j, -1), scene.future(j, 1)
    here = scene.samples[j].annotation_of(instance)
    a = prev.annotation_of(instance) if prev is not None else None
    b = nxt.annotation_of(instance) if nxt is not None else None
    first, last, span = a or here, b or here, (a is not None) + (b is not None)
    if span == 0:
        return np.zeros(2)
    return g2e[:2, :3] @ (last.center - first.center) / (span * KEY_DT)


def agent_world(scene: ProtocolScene, k: int, ego_to_global: np.ndarray, steps: int) -> World:
    """Footprints at 0.1 s steps 0..steps of sample k's agents (module doc), without the map."""
    g2e = invert_transform(ego_to_global)
    key_steps = int(np.ceil(steps * DT / KEY_DT))
    times = np.arange(steps + 1) * DT
    tokens: list[list[str]] = [[] for _ in times]
    boxes: list[list[np.ndarray]] = [[] for _ in times]
    tracks = {}
    for inst, rows in _instance_states(scene, k, key_steps, g2e).items():
        arr = np.array([r[:6] for r in rows], dtype=np.float64)  # (K, 6) time, x, y, heading, vx, vy
        length, width, category = rows[0][6], rows[0][7], rows[0][8]
        tracks[inst] = Track(is_agent(category), float(np.hypot(arr[0, 4], arr[0, 5])) if is_agent(category) else 0.0,
                             float(arr[0, 3]))
        heading = np.unwrap(arr[:, 3])
        for s, t in enumerate(times):
            if len(arr) == 1:
                x, y, h = arr[0, 1], arr[0, 2], arr[0, 3]
            elif arr[0, 0] <= t <= arr[-1, 0]:
                x, y, h = np.interp(t, arr[:, 0], arr[:, 1]), np.interp(t, arr[:, 0], arr[:, 2]), np.interp(t, arr[:, 0], heading)
            else:
                continue
            tokens[s].append(inst)
            boxes[s].append(_box(x, y, h, length, width))
    polys = [list(polygons_of(np.array(b))) if b else [] for b in boxes]
    return World(tokens, polys, tracks)


def _box(x: float, y: float, h: float, length: float, width: float) -> np.ndarray:
    """(5, 2) FL, RL, RR, FR, centre of a box."""
    f, l = np.array([np.cos(h), np.sin(h)]), np.array([-np.sin(h), np.cos(h)])
    c = np.array([x, y])
    return np.stack([c + f * length / 2 + l * width / 2, c - f * length / 2 + l * width / 2,
                     c - f * length / 2 - l * width / 2, c + f * length / 2 - l * width / 2, c])


def add_map(world: World, dataroot, location: str, ego_to_global: np.ndarray) -> World:
    """Fill the world's drivable, lane and intersection polygons (ego frame) from the map expansion."""
    from rctad.data.maps import local_geometry, map_index
    index = map_index(str(dataroot), location)

    def layer(name):
        return local_geometry(index, name, ego_to_global, MAP_HALF, MAP_HALF)
    world.lanes = layer("lane") + layer("lane_connector")
    world.drivable = layer("drivable_area") + layer("road_segment") + world.lanes
    world.intersections = layer("intersection")
    return world


def initial_state(record: SampleRecord) -> np.ndarray:
    """(11,) the ego at the current key frame (module doc): rear axle at the origin, heading 0."""
    hist, hmask = np.asarray(record.ego_history, float), np.asarray(record.ego_history_mask, bool)
    fut, fmask = np.asarray(record.ego_future, float), np.asarray(record.ego_future_mask, bool)
    prev = hist[-1] if len(hmask) and hmask[-1] else None
    nxt = fut[0] if len(fmask) and fmask[0] else None
    state = np.zeros(STATE_SIZE)
    if prev is not None and nxt is not None:
        state[VX] = (nxt[0] - prev[0]) / (2 * KEY_DT)
        state[AX] = (nxt[0] + prev[0]) / KEY_DT ** 2
    elif nxt is not None or prev is not None:
        state[VX] = (nxt[0] if nxt is not None else -prev[0]) / KEY_DT
    return state
