"""Checks on prediction files before anything is scored (`rctad score` on another system's outputs).

Each problem is refused with one line naming the file, the sample and the fix (rctad.errors.UserError):
a token that is not a sample of the split, a token given twice, a plan that is not [>= 6][2], motion
trajectories that are not [K][>= 12][2], a map polyline that is not [>= 2][2], a NaN or infinite
number, an unknown `frame` or class label, and samples of the split without a row (unless
`allow_missing`, which counts them instead). segmentation.npz is checked where it is read
(`predictions.read_segmentation`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from rctad.config import DETECTION_CLASSES, MAP_CLASSES
from rctad.errors import UserError
from rctad.evaluation.protocols.driver import PlanEntry

FRAMES = ("ego", "lidar")
PLAN_STEPS, MOTION_STEPS = 6, 12


@dataclass
class InputReport:
    """How many samples of the split each scored file covers (metrics.json "inputs")."""

    missing: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"missing_samples": dict(self.missing)}


def _finite(path: Path, token: str, what: str, a: np.ndarray) -> None:
    if not np.all(np.isfinite(a)):
        raise UserError(f"{path}: {what} of sample {token} holds NaN or inf; write finite numbers (metres)")


def check_tokens(path: Path, tokens: Iterable[str], split_tokens: Sequence[str], allow_missing: bool,
                 report: InputReport) -> None:
    """Duplicate / unknown / missing sample tokens of one file (duplicates: pass the list of rows' tokens)."""
    seen, known = set(), set(split_tokens)
    for t in tokens:
        if t in seen:
            raise UserError(f"{path}: sample {t} appears twice; keep one row per sample")
        if t not in known:
            raise UserError(f"{path}: sample {t} is not in the split being scored; score the split the "
                            f"predictions were made on (--split / --version) or drop the row")
        seen.add(t)
    missing = len(known - seen)
    if missing and not allow_missing:
        raise UserError(f"{path}: {missing} of {len(known)} samples of the split have no row; add them, or pass "
                        f"--allow-missing to score the others (the count is reported)")
    report.missing[path.name] = missing


def plan_entries(path: Path, rows: list[dict]) -> dict[str, PlanEntry]:
    """planning.jsonl rows -> token -> PlanEntry (docs/interfaces.md §3), every row checked."""
    out = {}
    for row in rows:
        token = row.get("sample_token")
        try:
            plan = np.asarray(row.get("plan"), dtype=np.float64)
        except (TypeError, ValueError):
            raise UserError(f"{path}: plan of sample {token} is not a list of numbers; write [[x, y] x 6]") from None
        if plan.ndim != 2 or plan.shape[0] < PLAN_STEPS or plan.shape[1] != 2:
            raise UserError(f"{path}: plan of sample {token} has shape {plan.shape}, expected ({PLAN_STEPS}, 2) "
                            f"(6 waypoints at 2 Hz, metres)")
        _finite(path, token, "plan", plan)
        frame = row.get("frame", "ego")
        if frame not in FRAMES:
            raise UserError(f"{path}: frame '{frame}' of sample {token} is unknown; use 'ego' or 'lidar'")
        out[token] = PlanEntry(plan, frame)
    return out


def check_motion_rows(path: Path, rows: list[dict]) -> None:
    for row in rows:
        token = row.get("sample_token")
        for a in row.get("agents", []) or []:
            try:
                traj = np.asarray(a.get("trajectories"), dtype=np.float64)
                center = np.asarray(a.get("center"), dtype=np.float64)
                score = float(a.get("score"))
            except (TypeError, ValueError):
                raise UserError(f"{path}: an agent of sample {token} has a non-numeric center, score or "
                                f"trajectories") from None
            bad_center = center.ndim != 1 or center.shape[0] not in (2, 3)
            if traj.ndim != 3 or traj.shape[1] < MOTION_STEPS or traj.shape[2] != 2 or bad_center:
                raise UserError(f"{path}: an agent of sample {token} has trajectories of shape {traj.shape} "
                                f"(expected [K][12][2]) or center of shape {center.shape}")
            _finite(path, token, "an agent's center / score / trajectories",
                    np.concatenate([traj.ravel(), center.ravel(), [score]]))
            label = a.get("label")
            if not (label in DETECTION_CLASSES or (isinstance(label, int) and 0 <= label < len(DETECTION_CLASSES))):
                raise UserError(f"{path}: label {label!r} of an agent of sample {token} is not a detection "
                                f"class name or index; use one of {', '.join(DETECTION_CLASSES)}")


def check_mapping_rows(path: Path, rows: list[dict]) -> None:
    """mapping.jsonl: each polyline a MAP_CLASSES label (name or index), a finite score, [>= 2][2] finite points."""
    for row in rows:
        token = row.get("sample_token")
        for p in row.get("polylines", []) or []:
            label = p.get("label") if isinstance(p, dict) else None
            if not (label in MAP_CLASSES or (isinstance(label, int) and 0 <= label < len(MAP_CLASSES))):
                raise UserError(f"{path}: label {label!r} of a polyline of sample {token} is not a map class "
                                f"name or index; use one of {', '.join(MAP_CLASSES)}")
            try:
                points = np.asarray(p.get("points"), dtype=np.float64)
                score = float(p.get("score"))
            except (TypeError, ValueError):
                raise UserError(f"{path}: a polyline of sample {token} has non-numeric points or score") from None
            if points.ndim != 2 or points.shape[0] < 2 or points.shape[1] != 2:
                raise UserError(f"{path}: a polyline of sample {token} has points of shape {points.shape}, "
                                f"expected [P >= 2][2] (ego frame, metres)")
            _finite(path, token, "a polyline's points / score", np.append(points.ravel(), score))
