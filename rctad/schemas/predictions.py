"""Row schemas of a predictions folder (docs/interfaces.md §3), checked before anything is scored.

Sources: the nuScenes devkit's submission format (nuscenes-devkit `eval/detection/README.md` and
`eval/tracking/README.md`: `meta` with five booleans, `results` mapping each sample token to boxes with
translation [3], size [3] (w, l, h, metres), rotation [4] (w, x, y, z), velocity [2], a class name of
the task and a score between 0 and 1, an attribute name or "" for detection, a tracking id for
tracking); our own rows for planning (6 waypoints at 2 Hz, VAD / UniAD horizon), motion (K modes of 12
positions, 6 s at 2 Hz) and mapping (polylines of >= 2 points). Every number must be finite; a JSON
boolean is not a number (strict mode).
"""
from __future__ import annotations

from typing import Annotated, Literal, Optional, Union

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from rctad.config import COMMANDS, DETECTION_CLASSES, MAP_CLASSES, TRACKING_CLASSES

PLAN_STEPS, MOTION_STEPS = 6, 12
# devkit: attribute names a detection box may carry ("" for classes without attributes)
ATTRIBUTES = ("", "vehicle.moving", "vehicle.parked", "vehicle.stopped", "pedestrian.moving",
              "pedestrian.standing", "pedestrian.sitting_lying_down", "cycle.with_rider", "cycle.without_rider")

Finite = Annotated[float, Field(strict=True, allow_inf_nan=False)]
Score = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0.0, le=1.0)]
NonNegative = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0.0)]
Token = Annotated[str, Field(strict=True, min_length=1)]
Index = Annotated[int, Field(strict=True, ge=0)]


def vec(item, n: int):
    """A list of exactly `n` items."""
    return Annotated[list[item], Field(min_length=n, max_length=n)]


Point = vec(Finite, 2)


class Row(BaseModel):
    model_config = ConfigDict(extra="allow", strict=True)


class PlanRow(Row):
    """planning.jsonl: one ego plan per sample; `command` indexes COMMANDS (VAD / SparseDrive order)."""
    sample_token: Token
    plan: vec(Point, PLAN_STEPS)                            # (6, 2) metres
    command: Optional[Annotated[int, Field(strict=True, ge=0, lt=len(COMMANDS))]] = None
    plans_per_command: Optional[vec(vec(Point, PLAN_STEPS), len(COMMANDS))] = None   # (3, 6, 2)
    frame: Literal["ego", "lidar"] = "ego"


def _class_label(names: tuple[str, ...]):
    """A class given by name or by index into `names` (strict: not a boolean)."""
    return Union[Literal[names], Annotated[int, Field(strict=True, ge=0, lt=len(names))]]


class Agent(Row):
    center: Annotated[list[Finite], Field(min_length=2, max_length=3)]   # (2,) or (3,) ego frame
    score: Score
    label: _class_label(DETECTION_CLASSES)
    trajectories: Annotated[list[vec(Point, MOTION_STEPS)], Field(min_length=1)]   # (K, 12, 2)
    mode_scores: Optional[list[Finite]] = None                                      # (K,)

    @model_validator(mode="after")
    def _modes_agree(self):
        if self.mode_scores is not None and len(self.mode_scores) != len(self.trajectories):
            raise ValueError(f"mode_scores has {len(self.mode_scores)} entries for {len(self.trajectories)} "
                             f"trajectories")
        return self


class MotionRow(Row):
    sample_token: Token
    agents: list[Agent] = []


class Polyline(Row):
    label: _class_label(MAP_CLASSES)
    score: Finite
    points: Annotated[list[Point], Field(min_length=2)]    # (P >= 2, 2) ego frame, metres


class MappingRow(Row):
    sample_token: Token
    polylines: list[Polyline] = []


class Meta(Row):
    """devkit: which sensors and data the method used."""
    use_camera: bool
    use_lidar: bool
    use_radar: bool
    use_map: bool
    use_external: bool


class Box(Row):
    sample_token: Token
    translation: vec(Finite, 3)          # global frame, metres
    size: vec(NonNegative, 3)            # w, l, h metres
    rotation: vec(Finite, 4)             # quaternion w, x, y, z
    velocity: vec(Finite, 2)             # global frame, m/s

    @field_validator("rotation")
    @classmethod
    def _unit_able(cls, q):
        if sum(v * v for v in q) == 0.0:
            raise ValueError("rotation is the zero quaternion; write a rotation (w, x, y, z)")
        return q


class DetectionBox(Box):
    detection_name: Literal[DETECTION_CLASSES]
    detection_score: Score
    attribute_name: Literal[ATTRIBUTES]


class TrackingBox(Box):
    tracking_id: Token
    tracking_name: Literal[TRACKING_CLASSES]
    tracking_score: Score


class _Submission(Row):
    meta: Meta

    @model_validator(mode="after")
    def _tokens_agree(self):
        """A box filed under one sample must name that sample (the devkit reads the key, not the box)."""
        for key, boxes in self.results.items():
            for i, box in enumerate(boxes):
                if box.sample_token != key:
                    raise ValueError(f"results[{key}][{i}] has sample_token {box.sample_token}, filed under {key}")
        return self


class DetectionSubmission(_Submission):
    results: dict[str, list[DetectionBox]]


class TrackingSubmission(_Submission):
    results: dict[str, list[TrackingBox]]


ROWS = {"planning.jsonl": PlanRow, "motion.jsonl": MotionRow, "mapping.jsonl": MappingRow}
SUBMISSIONS = {"detection.json": DetectionSubmission, "tracking.json": TrackingSubmission}
