"""Motion prediction metrics of Table II: minADE, minFDE, miss rate and EPA for car and pedestrian, the
toolkit's own definitions ("rctad" protocol; metrics.json "motion" block). SparseDrive's exact
computation is rctad.evaluation.protocols.motion_sparsedrive (docs/protocols.md).

Protocol (../shared/notes/metrics.md, "Table II"), written from the definitions published with
UniAD / ViP3D / SparseDrive:

* Each detected agent carries K = 6 modes x 12 future positions (6 s at 2 Hz), absolute, ego frame.
* Classes are grouped: "car" = car, truck, construction_vehicle, bus, trailer, motorcycle, bicycle;
  "pedestrian" alone (barrier / traffic cone are not evaluated). Matching happens within a group.
* Predictions with score < 0.2 are dropped. The detection class ranges (ego-centre distance: 50 m for
  the vehicles, 40 m for pedestrian / motorcycle / bicycle) filter predictions and GT alike, and GT boxes
  without lidar/radar points are not evaluated, as in the detection devkit.
* First pass: predictions of a group, over all samples, in descending score order, each takes the
  nearest still-unmatched GT of its group in its sample; centre distance < 2.0 m is a match (TP), else FP.
* For a matched pair, with the GT steps where the agent is annotated (the mask):
  minADE = min over modes of the mean error over those steps; minFDE = min over modes of the error at the
  last annotated step; miss = (min over modes of the max error over those steps) > 2.0 m.
  Each metric is the plain mean over matched pairs whose GT has at least one annotated step
  (UniAD/SparseDrive interpolate the same per-match errors along the recall curve like devkit TP
  errors; we report the plain mean and say so here). MR is the fraction of such pairs that miss.
* EPA (ViP3D): a second greedy pass in the same order; a prediction hits when the nearest unmatched GT
  is within 2.0 m and the min-mode error at that GT's last annotated step (at most step 12) is < 2.0 m.
  EPA = (hits - 0.5 * FP of the first pass) / number of GT agents of the group.
* A GT agent with no annotated future step (e.g. at the last key frame of a scene) cannot be scored for
  motion: it still takes part in matching (so a prediction on it is not a false positive), but it is
  neither a hit nor counted in the EPA denominator nor in the errors. (SparseDrive's code keeps such
  agents in the denominator, where no prediction can hit them, so even perfect predictions score
  EPA < 1; we leave them out and say so here.)
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Mapping, Sequence

import numpy as np

from rctad.config import DETECTION_CLASSES
from rctad.data.records import SampleRecord

MOTION_GROUPS = {
    "car": ("car", "truck", "construction_vehicle", "bus", "trailer", "motorcycle", "bicycle"),
    "pedestrian": ("pedestrian",),
}
CLASS_RANGE = {"car": 50.0, "truck": 50.0, "bus": 50.0, "trailer": 50.0, "construction_vehicle": 50.0,
               "pedestrian": 40.0, "motorcycle": 40.0, "bicycle": 40.0, "traffic_cone": 30.0, "barrier": 30.0}
SCORE_THRESHOLD = 0.2
MATCH_DISTANCE = 2.0
MISS_THRESHOLD = 2.0
EPA_FDE_THRESHOLD = 2.0
PROTOCOL = "rctad motion (greedy by score, 2 m; plain mean over matches with a future)"


@dataclass
class AgentPrediction:
    """One predicted agent in the ego frame."""

    center: np.ndarray          # (2,)
    score: float
    label: str                  # a DETECTION_CLASSES name
    trajectories: np.ndarray    # (K, T, 2) absolute ego-frame positions


def class_name(label) -> str:
    """An int index into DETECTION_CLASSES or a class name -> the class name."""
    if isinstance(label, str):
        return label
    return DETECTION_CLASSES[int(label)]


def group_of(name: str) -> str | None:
    for group, members in MOTION_GROUPS.items():
        if name in members:
            return group
    return None


def in_class_range(xy: np.ndarray, name: str) -> bool:
    return float(np.linalg.norm(np.asarray(xy, float)[:2])) < CLASS_RANGE.get(name, 0.0)


def displacement_errors(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> tuple[float, float, bool] | None:
    """(K, T, 2) modes, (T, 2) GT, (T,) mask -> (minADE, minFDE, miss); None when no step is annotated."""
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return None
    steps = np.flatnonzero(mask)
    err = np.linalg.norm(np.asarray(pred, float)[:, steps] - np.asarray(gt, float)[steps][None], axis=-1)  # (K, S)
    return float(err.mean(axis=1).min()), float(err[:, -1].min()), bool(err.max(axis=1).min() > MISS_THRESHOLD)


def final_step_error(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray, final_step: int = 12) -> float:
    """Min-mode error at the GT's last annotated step (at most `final_step`); inf when none is annotated."""
    mask = np.asarray(mask, dtype=bool)[:final_step]
    if not mask.any():
        return float("inf")
    t = int(np.flatnonzero(mask)[-1])
    return float(np.linalg.norm(np.asarray(pred, float)[:, t] - np.asarray(gt, float)[t][None], axis=-1).min())


@dataclass
class _GT:
    center: np.ndarray          # (2,)
    future: np.ndarray          # (T, 2)
    mask: np.ndarray            # (T,)


def _gt_agents(record: SampleRecord, group: str) -> list[_GT]:
    out = []
    b = record.boxes
    for i in range(len(b)):
        name = class_name(b.label[i])
        if group_of(name) == group and b.num_pts[i] > 0 and in_class_range(b.center[i], name):
            out.append(_GT(np.asarray(b.center[i, :2], float), record.agent_future[i], record.agent_future_mask[i]))
    return out


def _pred_agents(agents: Sequence[AgentPrediction], group: str) -> list[AgentPrediction]:
    return [a for a in agents if group_of(a.label) == group and a.score >= SCORE_THRESHOLD
            and in_class_range(a.center, a.label)]


def _nearest_free(pred: AgentPrediction, gts: list[_GT], taken: set[int]) -> tuple[int | None, float]:
    best, best_d = None, float("inf")
    for j, g in enumerate(gts):
        if j not in taken:
            d = float(np.linalg.norm(np.asarray(pred.center, float)[:2] - g.center))
            if d < best_d:
                best, best_d = j, d
    return best, best_d


@dataclass
class GroupMotionResult:
    minADE: float | None
    minFDE: float | None
    MR: float | None
    EPA: float | None
    num_gt: int
    num_tp: int
    num_fp: int

    def to_dict(self) -> dict:
        return dict(self.__dict__)

    @classmethod
    def from_dict(cls, d: dict) -> "GroupMotionResult":
        return cls(**d)


@dataclass
class MotionResult:
    groups: dict[str, GroupMotionResult] = field(default_factory=dict)
    protocol: str = PROTOCOL

    def to_dict(self) -> dict:
        """metrics.json's "motion" block (docs/interfaces.md §4): "protocol", then one entry per group."""
        return {"protocol": self.protocol, **{g: r.to_dict() for g, r in self.groups.items()}}

    @classmethod
    def from_dict(cls, d: dict) -> "MotionResult":
        """Every key but "protocol" is a group (`MOTION_GROUPS`: car, pedestrian)."""
        return cls({g: GroupMotionResult.from_dict(r) for g, r in d.items() if g != "protocol"}, d["protocol"])


def _score_group(samples: list[tuple[list[_GT], list[AgentPrediction]]]) -> GroupMotionResult:
    order = sorted(((p.score, s, k) for s, (_, preds) in enumerate(samples) for k, p in enumerate(preds)),
                   key=lambda x: -x[0])  # stable: ties keep sample order
    num_gt = sum(int(g.mask.any()) for gts, _ in samples for g in gts)  # agents with a scorable future
    taken = [set() for _ in samples]
    errors, fp = [], 0
    for _, s, k in order:  # first pass: detection matching
        gts, preds = samples[s]
        j, d = _nearest_free(preds[k], gts, taken[s])
        if j is None or d >= MATCH_DISTANCE:
            fp += 1
            continue
        taken[s].add(j)
        e = displacement_errors(preds[k].trajectories, gts[j].future, gts[j].mask)
        if e is not None:
            errors.append(e)
    hits, taken = 0, [set() for _ in samples]
    for _, s, k in order:  # second pass: EPA
        gts, preds = samples[s]
        j, d = _nearest_free(preds[k], gts, taken[s])
        if j is not None and d < MATCH_DISTANCE and \
                final_step_error(preds[k].trajectories, gts[j].future, gts[j].mask) < EPA_FDE_THRESHOLD:
            taken[s].add(j)
            hits += 1
    num_tp = len(order) - fp  # includes matches to GT without a future (not scored)
    arr = np.array(errors, dtype=float).reshape(-1, 3)
    mean = (lambda c: float(arr[:, c].mean())) if len(arr) else (lambda c: None)
    epa = (hits - 0.5 * fp) / num_gt if num_gt else None
    return GroupMotionResult(mean(0), mean(1), mean(2), epa, num_gt, num_tp, fp)


def evaluate_motion(records: Iterable[SampleRecord],
                    predictions: Mapping[str, Sequence[AgentPrediction]]) -> MotionResult:
    """Score per-sample agent predictions (token -> agents) against the records' GT agent futures.

    A sample without an entry in `predictions` has no predicted agents (its GT still counts).
    """
    records = list(records)
    result = MotionResult()
    for group in MOTION_GROUPS:
        samples = [(_gt_agents(r, group), _pred_agents(predictions.get(r.token, ()), group)) for r in records]
        result.groups[group] = _score_group(samples)
    return result


def agents_from_json(agents: Sequence[dict]) -> list[AgentPrediction]:
    """motion.jsonl `agents` entries (docs/interfaces.md §3) -> AgentPrediction list."""
    out = []
    for a in agents:
        traj = np.asarray(a["trajectories"], dtype=np.float64)  # (K, T, 2)
        if traj.ndim != 3 or traj.shape[-1] != 2:
            raise ValueError(f"motion agent trajectories must be [K][T][2], got shape {traj.shape}")
        out.append(AgentPrediction(np.asarray(a["center"], float)[:2], float(a["score"]), class_name(a["label"]), traj))
    return out
