"""Open-loop planning metrics of Table I: L2 and collision rate at 1 / 2 / 3 s, the toolkit's own
ego-frame definitions ("rctad" protocol; metrics.json "planning" block). They borrow the references'
reductions and SparseDrive's collision test but are not any reference's computation: the frame, the
sample set and the obstacles differ. The reference-exact protocols (vad, uniad, sparsedrive) live in
rctad.evaluation.protocols (docs/protocols.md).

Protocol (../shared/notes/metrics.md, "Table I"), written from the published definitions of
ST-P3 / VAD / SparseDrive / UniAD:

* Horizon: T_plan = 6 ego waypoints at 2 Hz in the current ego frame; 1 s, 2 s, 3 s are steps 2, 4, 6.
* A sample counts only when all 6 GT future steps are valid (samples at the end of a scene are skipped).
* Per-step values are averaged over the counted samples first. Two ways to read "the value at t":
  - averaged (PROTOCOL_AVERAGED, the default): the mean of the per-step values of steps 1..2t;
  - at t (PROTOCOL_AT_T): the per-step value at step 2t.
  "avg" is the mean of the 1 s, 2 s and 3 s values under the same protocol. Both are always computed.
* L2: Euclidean distance between predicted and GT waypoint at each step (metres).
* Collision (SparseDrive variant): the ego is a 4.084 m x 1.85 m box at each predicted waypoint, its yaw
  from central differences of the trajectory with the origin (the current ego position) prepended, the
  last step from a backward difference; when the trajectory moves less than 0.5 m from its first to
  its last waypoint every yaw is "straight ahead". SparseDrive's lidar frame has +y forward, so it
  writes that yaw as pi/2; in our ego frame (+x forward) it is 0. SparseDrive's trajectories are
  LIDAR_TOP positions and its box centre lies 0.5 m ahead of the lidar; ours are ego (rear-axle)
  positions, so the centre is shifted 0.5 m + the lidar's forward offset on the nuScenes rig
  (0.943 m; `rctad synth` uses the same rig) along the yaw: the same box on the car. A step collides when that footprint intersects (shapely) the footprint of any
  GT box with lidar/radar points among the future sample's boxes at that step; a step where the GT
  trajectory itself collides is not counted. Collision rates are reported in percent.
* Constant-velocity baseline: from the past only (`ego_history`): the displacement of the last half
  second, repeated over the horizon (zero where no past frame exists). It shows how much a planner
  adds over extrapolation.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Mapping

import numpy as np
from shapely.geometry import Polygon

from rctad.data.records import Boxes, SampleRecord
from rctad.errors import UserError
from rctad.evaluation.block import known_and_extra
from rctad.geometry import EGO_BOX, box_footprint

EGO_LENGTH = EGO_BOX.length
EGO_WIDTH = EGO_BOX.width
LIDAR_FORWARD_OFFSET = 0.943  # LIDAR_TOP x in the nuScenes ego frame (rear axle), metres
EGO_CENTER_OFFSET = EGO_BOX.center_offset  # SparseDrive's 0.5 m ahead of the lidar
STATIC_MOVE_THRESHOLD = 0.5
HORIZONS = {"1s": 2, "2s": 4, "3s": 6}  # name -> step count (2 Hz)
PROTOCOL_AVERAGED = "rctad ego frame, averaged over steps 1..2t (VAD/ST-P3 reduction)"
PROTOCOL_AT_T = "rctad ego frame, value at step 2t (UniAD reduction)"
COLLISION_VARIANT = "SparseDrive box-polygon"


def l2_per_step(plan: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """(T, 2), (T, 2) -> (T,) Euclidean error per waypoint."""
    return np.linalg.norm(np.asarray(plan, float) - np.asarray(gt, float), axis=-1)


def trajectory_yaw(traj: np.ndarray) -> np.ndarray:
    """(T, 2) ego waypoints -> (T,) yaw of the ego box at each waypoint (SparseDrive rule, module doc)."""
    traj = np.asarray(traj, dtype=np.float64)
    if np.linalg.norm(traj[-1] - traj[0]) < STATIC_MOVE_THRESHOLD:
        return np.zeros(len(traj))  # "straight ahead" in the x-forward ego frame
    path = np.concatenate([np.zeros((1, 2)), traj], axis=0)  # (T + 1, 2), origin first
    delta = np.empty_like(traj)  # (T, 2)
    delta[:-1] = path[2:] - path[:-2]  # central differences for steps 1..T-1
    delta[-1] = path[-1] - path[-2]  # backward difference at the last step
    return np.arctan2(delta[:, 1], delta[:, 0])


def ego_footprints(traj: np.ndarray) -> list[Polygon]:
    """(T, 2) waypoints -> T ego-box polygons, centre shifted EGO_CENTER_OFFSET forward along the yaw."""
    traj = np.asarray(traj, dtype=np.float64)
    yaw = trajectory_yaw(traj)
    centres = traj + EGO_CENTER_OFFSET * np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
    return [Polygon(box_footprint(c, (EGO_WIDTH, EGO_LENGTH), a)) for c, a in zip(centres, yaw)]


def box_polygons(boxes: Boxes) -> list[Polygon]:
    """Footprints of the boxes that the protocol counts (those with lidar/radar points)."""
    keep = np.flatnonzero(np.asarray(boxes.num_pts) > 0)
    return [Polygon(box_footprint(boxes.center[i, :2], boxes.wlh[i, :2], boxes.yaw[i])) for i in keep]


def collisions_per_step(traj: np.ndarray, future_boxes: list[Boxes]) -> np.ndarray:
    """(T, 2) trajectory and T future box sets -> (T,) bool: ego box intersects some GT box."""
    out = np.zeros(len(traj), dtype=bool)
    for t, ego in enumerate(ego_footprints(traj)):
        if t < len(future_boxes):
            out[t] = any(ego.intersects(p) for p in box_polygons(future_boxes[t]))
    return out


def constant_velocity_plan(history: np.ndarray, history_mask: np.ndarray, steps: int = 6) -> np.ndarray:
    """Baseline from the past only: (T_p2p, 2) history (oldest first, current frame) -> (steps, 2)."""
    history_mask = np.asarray(history_mask, dtype=bool)
    if len(history_mask) == 0 or not history_mask[-1]:
        return np.zeros((steps, 2))
    velocity = -np.asarray(history[-1], dtype=np.float64)  # displacement per 0.5 s step into (0, 0)
    return velocity[None] * np.arange(1, steps + 1)[:, None]


PROTOCOL_NAMES = {"vad": PROTOCOL_AVERAGED, "averaged": PROTOCOL_AVERAGED, "st-p3": PROTOCOL_AVERAGED,
                  "uniad": PROTOCOL_AT_T, "at_t": PROTOCOL_AT_T, "at-t": PROTOCOL_AT_T,
                  PROTOCOL_AVERAGED.lower(): PROTOCOL_AVERAGED, PROTOCOL_AT_T.lower(): PROTOCOL_AT_T}


def resolve_protocol(name: str) -> str:
    """'vad' (default, averaged) or 'uniad' (at t), or a full protocol name -> the protocol name."""
    try:
        return PROTOCOL_NAMES[str(name).strip().lower()]
    except KeyError:
        raise UserError(f"unknown planning protocol '{name}'; use 'vad' (averaged, default) or 'uniad' (at t)") from None


def at_horizons(per_step: np.ndarray, protocol: str) -> dict[str, float]:
    """(T,) per-step means -> {"1s", "2s", "3s", "avg"} under the named protocol."""
    per_step = np.asarray(per_step, dtype=np.float64)
    protocol = resolve_protocol(protocol)
    if protocol == PROTOCOL_AVERAGED:
        values = {k: float(per_step[:n].mean()) for k, n in HORIZONS.items()}
    elif protocol == PROTOCOL_AT_T:
        values = {k: float(per_step[n - 1]) for k, n in HORIZONS.items()}
    else:
        raise ValueError(f"unknown planning protocol {protocol!r}")
    values["avg"] = float(np.mean(list(values.values())))
    return values


@dataclass
class PlanningResult:
    """Per-step means over the counted samples; `to_dict` renders metrics.json's "planning" block."""

    l2: np.ndarray              # (T,) metres
    collision: np.ndarray       # (T,) percent
    cv_l2: np.ndarray           # (T,) constant-velocity baseline, metres
    cv_collision: np.ndarray    # (T,) percent
    num_samples: int
    num_skipped: int            # incomplete GT future
    num_missing: int            # complete GT future but no prediction
    protocol: str = PROTOCOL_AVERAGED
    ego_status_input: bool = False

    def summary(self, protocol: str) -> dict:
        return {"L2": _nan_dict(self.l2, protocol, self.num_samples),
                "collision": _nan_dict(self.collision, protocol, self.num_samples)}

    def metrics(self) -> "PlanningMetrics":
        """The "planning" block as a record: both reductions, the baseline's, the per-step means."""
        other = PROTOCOL_AT_T if self.protocol == PROTOCOL_AVERAGED else PROTOCOL_AVERAGED
        reduced = {"protocol": other, **self.summary(other)}
        mine = self.summary(self.protocol)
        return PlanningMetrics(
            self.protocol, COLLISION_VARIANT, self.ego_status_input, mine["L2"], mine["collision"],
            baseline_cv={"protocol": self.protocol, "L2": _nan_dict(self.cv_l2, self.protocol, self.num_samples),
                         "collision": _nan_dict(self.cv_collision, self.protocol, self.num_samples)},
            per_step={"L2": _floats(self.l2), "collision": _floats(self.collision)},
            num_samples=self.num_samples, num_skipped=self.num_skipped, num_missing=self.num_missing,
            **({"uniad": reduced} if other == PROTOCOL_AT_T else {"vad": reduced}))

    def to_dict(self) -> dict:
        return self.metrics().to_dict()


@dataclass
class PlanningMetrics:
    """metrics.json's "planning" block (docs/interfaces.md §4) as a record; values at the horizons
    ({"1s", "2s", "3s", "avg"}) stay dicts. `uniad` / `vad`: the other reduction (one of them is set);
    `planner_inputs`: the sentence the writer of the run adds (rctad.evaluation.runner, rctad.baselines)."""

    protocol: str
    collision_variant: str
    ego_status_input: bool
    L2: dict
    collision: dict
    baseline_cv: dict
    per_step: dict
    num_samples: int
    num_skipped: int
    num_missing: int
    uniad: dict | None = None
    vad: dict | None = None
    planner_inputs: str | None = None
    extra: dict = field(default_factory=dict)

    KEYS = ("protocol", "collision_variant", "ego_status_input", "L2", "collision", "uniad", "vad", "baseline_cv",
            "per_step", "num_samples", "num_skipped", "num_missing", "planner_inputs")
    OPTIONAL = ("uniad", "vad", "planner_inputs")   # written only when set

    def to_dict(self) -> dict:
        out = {k: getattr(self, k) for k in self.KEYS}
        return {**{k: v for k, v in out.items() if v is not None or k not in self.OPTIONAL}, **self.extra}

    @classmethod
    def from_dict(cls, d: dict) -> "PlanningMetrics":
        required = [k for k in cls.KEYS if k not in cls.OPTIONAL]
        return cls(*(d[k] for k in required), **{k: d.get(k) for k in cls.OPTIONAL},
                   extra=known_and_extra(d, cls.KEYS))


def _nan_dict(per_step: np.ndarray, protocol: str, n: int) -> dict:
    if n == 0:
        return {k: None for k in (*HORIZONS, "avg")}
    return at_horizons(per_step, protocol)


def _floats(a: np.ndarray) -> list:
    return [None if not np.isfinite(v) else float(v) for v in np.asarray(a, float)]


@dataclass
class PlanningAccumulator:
    """Adds one sample at a time (scene order does not matter); `result()` gives the split's numbers."""

    steps: int = 6
    _l2: list = field(default_factory=list)
    _col: list = field(default_factory=list)
    _cv_l2: list = field(default_factory=list)
    _cv_col: list = field(default_factory=list)
    skipped: int = 0
    missing: int = 0

    def add(self, plan: np.ndarray | None, record: SampleRecord) -> bool:
        """Score one sample; False when it is skipped (incomplete future) or has no prediction."""
        mask = np.asarray(record.ego_future_mask, dtype=bool)[: self.steps]
        if len(mask) < self.steps or not mask.all() or len(record.future_boxes) < self.steps:
            self.skipped += 1
            return False
        if plan is None:
            self.missing += 1
            return False
        gt = np.asarray(record.ego_future, dtype=np.float64)[: self.steps]  # (T, 2)
        boxes = record.future_boxes[: self.steps]
        gt_col = collisions_per_step(gt, boxes)  # (T,)
        cv = constant_velocity_plan(record.ego_history, record.ego_history_mask, self.steps)
        for traj, l2s, cols in ((np.asarray(plan, float)[: self.steps], self._l2, self._col),
                                (cv, self._cv_l2, self._cv_col)):
            if traj.shape != (self.steps, 2):
                raise ValueError(f"plan of sample {record.token} has shape {traj.shape}, expected ({self.steps}, 2)")
            l2s.append(l2_per_step(traj, gt))
            cols.append(collisions_per_step(traj, boxes) & ~gt_col)
        return True

    def result(self, protocol: str = PROTOCOL_AVERAGED, ego_status_input: bool = False) -> PlanningResult:
        def mean(rows, scale=1.0):
            return np.mean(rows, axis=0) * scale if rows else np.full(self.steps, np.nan)

        protocol = resolve_protocol(protocol)
        return PlanningResult(mean(self._l2), mean(self._col, 100.0), mean(self._cv_l2),
                              mean(self._cv_col, 100.0), len(self._l2), self.skipped, self.missing,
                              protocol, ego_status_input)


def evaluate_planning(records: Iterable[SampleRecord], plans: Mapping[str, np.ndarray],
                      protocol: str = PROTOCOL_AVERAGED, ego_status_input: bool = False) -> PlanningResult:
    """Score `plans` (sample token -> (6, 2) ego-frame waypoints) against the records' GT futures."""
    acc = PlanningAccumulator()
    for record in records:
        plan = plans.get(record.token)
        acc.add(None if plan is None else np.asarray(plan, dtype=np.float64), record)
    return acc.result(protocol, ego_status_input)
