"""What the planning protocols share: plans in the lidar frame, per-step L2, the two reductions of
per-step values to "at 1 s / 2 s / 3 s", and the result block every protocol writes to metrics.json.

A plan file row says its frame (`"frame": "ego"`, the default, or `"lidar"`; docs/interfaces.md §3).
An ego-frame plan is a rear-axle trajectory; the lidar-frame protocols compare future lidar *origins*,
so `ego_plan_to_lidar` moves each waypoint by the lidar's lever arm turned by the plan's own heading
(central differences, the SparseDrive yaw rule of rctad.evaluation.planning.trajectory_yaw) and then
into the current lidar frame: the same points the converters produce from poses.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rctad.evaluation.planning import trajectory_yaw
from rctad.geometry import invert_transform

HORIZON_STEPS = {"1s": 2, "2s": 4, "3s": 6}
STEPS = 6


def ego_plan_to_lidar(plan_ego: np.ndarray, lidar_to_ego: np.ndarray) -> np.ndarray:
    """(T, 2) rear-axle waypoints in the current ego frame -> (T, 2) lidar origins in the lidar frame."""
    plan_ego = np.asarray(plan_ego, dtype=np.float64)
    yaw = trajectory_yaw(plan_ego)  # (T,) 0 = straight ahead when static
    arm = lidar_to_ego[:2, 3]  # lidar position on the car (ego frame at the current time)
    c, s = np.cos(yaw), np.sin(yaw)
    origins = plan_ego + np.stack([c * arm[0] - s * arm[1], s * arm[0] + c * arm[1]], axis=1)  # (T, 2)
    pts = np.concatenate([origins, np.full((len(origins), 1), lidar_to_ego[2, 3])], axis=1)  # (T, 3)
    e2l = invert_transform(lidar_to_ego)
    return (pts @ e2l[:3, :3].T + e2l[:3, 3])[:, :2]


def plan_in_lidar(plan: np.ndarray, frame: str, lidar_to_ego: np.ndarray) -> np.ndarray:
    """A plan as read from planning.jsonl (its `frame`) -> (T, 2) in the current lidar frame."""
    return np.asarray(plan, float) if frame == "lidar" else ego_plan_to_lidar(plan, lidar_to_ego)


def l2_masked(plan: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(T, 2), (T, 2), (T,) -> (T,): sqrt(sum((plan - gt)^2 * mask)), UniAD's / SparseDrive's
    `compute_L2` (a masked step contributes 0)."""
    d2 = ((np.asarray(plan, float) - np.asarray(gt, float)) ** 2) * np.asarray(mask, float)[:, None]
    return np.sqrt(d2.sum(axis=-1))


def averaged(per_step: np.ndarray) -> dict[str, float]:
    """ST-P3 / VAD / SparseDrive reduction: value at t = mean of the per-step values of steps 1..2t."""
    out = {k: float(np.mean(per_step[:n])) for k, n in HORIZON_STEPS.items()}
    out["avg"] = float(np.mean(list(out.values())))
    return out


def at_step(per_step: np.ndarray) -> dict[str, float]:
    """UniAD reduction: value at t = the per-step value at step 2t."""
    out = {k: float(per_step[n - 1]) for k, n in HORIZON_STEPS.items()}
    out["avg"] = float(np.mean(list(out.values())))
    return out


@dataclass
class ProtocolPlanning:
    """One protocol's planning numbers; `to_dict` is its block under metrics.json protocols.planning."""

    name: str                   # registry name: vad | uniad | sparsedrive
    label: str                  # what a reader sees: reference, reduction, frame, collision
    reference: str              # the reference file and function the rules come from
    l2: np.ndarray              # (T,) per-step mean over the counted samples, metres
    collision: np.ndarray       # (T,) per-step rate, percent
    reduction: str              # "averaged" | "at_step"
    num_samples: int
    num_skipped: int
    num_missing: int
    frame: str = "LIDAR_TOP"
    collision_rule: str = ""

    def horizons(self, per_step: np.ndarray) -> dict:
        if self.num_samples == 0:
            return {k: None for k in (*HORIZON_STEPS, "avg")}
        return (averaged if self.reduction == "averaged" else at_step)(per_step)

    def to_dict(self) -> dict:
        return {"protocol": self.label, "reference": self.reference, "frame": self.frame,
                "reduction": self.reduction, "collision_rule": self.collision_rule,
                "L2": self.horizons(self.l2), "collision": self.horizons(self.collision),
                "per_step": {"L2": _floats(self.l2), "collision": _floats(self.collision)},
                "num_samples": self.num_samples, "num_skipped": self.num_skipped, "num_missing": self.num_missing}


def _floats(a: np.ndarray) -> list:
    return [None if not np.isfinite(v) else float(v) for v in np.asarray(a, float)]


def mean_rows(rows: list, steps: int = STEPS, scale: float = 1.0) -> np.ndarray:
    return np.mean(rows, axis=0) * scale if rows else np.full(steps, np.nan)
