"""Corruption schedules over a scene: which frames, which cameras, what severity, which type.

Strings (the CLI's): frames ``all`` | ``P`` (a fraction, e.g. ``0.3``) | ``bursts:L:M`` (bursts of L
frames every M frames, phase drawn per scene) | ``bursts:L:M:P`` (phase P); cameras ``all`` |
``CAM_FRONT,CAM_BACK`` or ``0,3`` (a subset by name or index) | ``k:N`` (N cameras drawn per scene,
the same in every frame) | ``k:N:frame`` (drawn again in every frame); severity ``S`` (1..5) |
``ramp:A:B`` (linear from A at the first frame to B at the last, rounded half up).

A fraction selects exactly round(P * num_frames) frames of each scene (a per-scene permutation).
A family as the type (``blur``; also ``all`` or a comma list) picks one of its members for each
(scene, frame, camera), uniformly, from its own seeded draw.

Every random choice comes from its own numpy Generator seeded with
``SeedSequence([purpose, seed, crc32(scene_name), frame, camera])`` (zlib.crc32, not Python's
salted `hash`), so the images depend only on (seed, scene, frame, camera), never on worker count
or call order.

The severity is checked once, when its `SeverityRule` is made (by `parse` or in code), and the
type once, when the `Schedule` is made; `Schedule.hit` then says what falls on one camera of one
frame, and `faults.apply_to_frame` applies it without checking either again.
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from rctad.errors import UserError

from .base import SEVERITIES
from .faults import Frame, Hit, apply_to_frame
from .registry import check_severity, get, resolve

# The nuScenes camera order (the same as rctad.config.CAMERAS; a test keeps them equal).
NUSCENES_CAMERAS = ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_RIGHT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_FRONT_LEFT")
_FRAMES, _CAMERAS, _TYPE, _PIXELS = 1, 2, 3, 4  # purposes: independent random streams


def scene_key(scene_name: str) -> int:
    """A stable 32-bit key of the scene name (zlib.crc32 of its UTF-8 bytes)."""
    return zlib.crc32(str(scene_name).encode("utf-8"))


def _rng(purpose: int, seed: int, scene: str, frame: int = 0, camera: int = 0) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([purpose, seed, scene_key(scene), frame, camera]))


def pixel_seed_of(seed: int, scene_name: str, frame_index: int, camera_index: int) -> np.random.SeedSequence:
    """The seed of a corruption's own random draws on one camera of one frame (also nuScenes-C targets')."""
    return np.random.SeedSequence([_PIXELS, seed, scene_key(scene_name), frame_index, camera_index])


def _int(text: str, what: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise UserError(f"{what}: {text!r} is not an integer") from None


@dataclass(frozen=True)
class FrameRule:
    """Which frames of a scene: `kind` all | fraction | bursts."""

    kind: str = "all"
    fraction: float = 1.0
    length: int = 0
    every: int = 0
    phase: Optional[int] = None  # bursts: None draws a phase in [0, every) per scene

    FORMS = "frames must be 'all', a fraction in [0, 1] like '0.3', 'bursts:L:M' or 'bursts:L:M:PHASE'"

    @classmethod
    def parse(cls, text: str) -> "FrameRule":
        text = str(text).strip()
        if text == "all":
            return cls()
        if text.startswith("bursts:"):
            parts = text.split(":")[1:]
            if len(parts) not in (2, 3):
                raise UserError(f"{cls.FORMS}; got {text!r}")
            length, every = _int(parts[0], "burst length"), _int(parts[1], "burst period")
            phase = _int(parts[2], "burst phase") if len(parts) == 3 else None
            if not 1 <= length <= every or (phase is not None and phase < 0):
                raise UserError(f"bursts:L:M needs 1 <= L <= M and a phase >= 0; got {text!r}")
            return cls("bursts", length=length, every=every, phase=phase)
        try:
            p = float(text)
        except ValueError:
            raise UserError(f"{cls.FORMS}; got {text!r}") from None
        if not 0.0 <= p <= 1.0:
            raise UserError(f"{cls.FORMS}; got {text!r}")
        return cls("fraction", fraction=p)

    def __str__(self) -> str:
        if self.kind == "fraction":
            return f"{self.fraction:g}"
        if self.kind == "bursts":
            return f"bursts:{self.length}:{self.every}" + ("" if self.phase is None else f":{self.phase}")
        return "all"

    def selects(self, seed: int, scene: str, frame: int, num_frames: int) -> bool:
        if self.kind == "fraction":
            count = int(np.floor(self.fraction * num_frames + 0.5))
            rank = _rng(_FRAMES, seed, scene).permutation(num_frames)[frame]
            return bool(rank < count)
        if self.kind == "bursts":
            phase = self.phase if self.phase is not None else int(_rng(_FRAMES, seed, scene).integers(self.every))
            return (frame - phase) % self.every < self.length
        return True


@dataclass(frozen=True)
class CameraRule:
    """Which cameras: `kind` all | subset (`indices`) | random (`k` per scene, or per frame)."""

    kind: str = "all"
    indices: tuple = ()
    k: int = 0
    per_frame: bool = False

    FORMS = "cameras must be 'all', names or indices like 'CAM_FRONT,CAM_BACK' or '0,3', 'k:N' or 'k:N:frame'"

    @classmethod
    def parse(cls, text: str, camera_names: Sequence[str] = NUSCENES_CAMERAS) -> "CameraRule":
        text = str(text).strip()
        if text == "all":
            return cls()
        if text.startswith("k:"):
            parts = text.split(":")[1:]
            if len(parts) not in (1, 2) or (len(parts) == 2 and parts[1] != "frame"):
                raise UserError(f"{cls.FORMS}; got {text!r}")
            k = _int(parts[0], "camera count")
            if not 1 <= k <= len(camera_names):
                raise UserError(f"k:N needs 1 <= N <= {len(camera_names)}; got {text!r}")
            return cls("random", k=k, per_frame=len(parts) == 2)
        indices = []
        for part in (p.strip() for p in text.split(",")):
            if part in camera_names:
                indices.append(list(camera_names).index(part))
            elif part.isdigit() and int(part) < len(camera_names):
                indices.append(int(part))
            else:
                raise UserError(f"unknown camera {part!r}; valid: {', '.join(camera_names)} "
                                f"or indices 0..{len(camera_names) - 1} ({cls.FORMS})")
            if indices.count(indices[-1]) > 1:
                raise UserError(f"camera {part!r} is named twice in --cameras {text!r}; name each camera once")
        return cls("subset", indices=tuple(sorted(indices)))

    def __str__(self) -> str:
        if self.kind == "subset":
            return ",".join(map(str, self.indices))
        if self.kind == "random":
            return f"k:{self.k}" + (":frame" if self.per_frame else "")
        return "all"

    def chosen(self, seed: int, scene: str, frame: int, num_cameras: int) -> frozenset:
        if self.kind == "subset":
            return frozenset(self.indices)
        if self.kind == "random":
            rng = _rng(_CAMERAS, seed, scene, frame if self.per_frame else 0)
            return frozenset(int(i) for i in rng.choice(num_cameras, size=self.k, replace=False))
        return frozenset(range(num_cameras))


@dataclass(frozen=True)
class SeverityRule:
    """A fixed severity (`end` None) or a linear ramp from `start` to `end` over the scene; its levels
    are checked here, on creation (UserError unless each is one of SEVERITIES), and nowhere after."""

    start: int = 3
    end: Optional[int] = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", check_severity(self.start))
        if self.end is not None:
            object.__setattr__(self, "end", check_severity(self.end))

    @classmethod
    def parse(cls, text) -> "SeverityRule":
        text = str(text).strip()
        forms = f"severity must be one of {', '.join(map(str, SEVERITIES))} or 'ramp:A:B'"
        if text.startswith("ramp:"):
            parts = text.split(":")[1:]
            if len(parts) != 2:
                raise UserError(f"{forms}; got {text!r}")
            return cls(_int(parts[0], "ramp start"), _int(parts[1], "ramp end"))
        try:
            level = int(text)
        except ValueError:
            raise UserError(f"{forms}; got {text!r}") from None
        return cls(level)

    def __str__(self) -> str:
        return str(self.start) if self.end is None else f"ramp:{self.start}:{self.end}"

    def at(self, frame: int, num_frames: int) -> int:
        if self.end is None or num_frames <= 1:
            return self.start
        t = frame / (num_frames - 1)
        return int(np.floor(self.start + (self.end - self.start) * t + 0.5))


@dataclass(frozen=True)
class Schedule:
    """A corruption schedule: the type (or family), severity, frames, cameras and seed."""

    type: str
    severity: SeverityRule = field(default_factory=SeverityRule)
    frames: FrameRule = field(default_factory=FrameRule)
    cameras: CameraRule = field(default_factory=CameraRule)
    seed: int = 0
    camera_names: tuple = NUSCENES_CAMERAS
    members: tuple = field(init=False, repr=False, compare=False, default=())   # the type names `type` means

    def __post_init__(self) -> None:
        object.__setattr__(self, "members", tuple(resolve(self.type)))  # UserError listing the valid names on an unknown one
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise UserError(f"seed must be a non-negative integer, got {self.seed!r}")
        if not isinstance(self.severity, SeverityRule):
            raise TypeError(f"severity must be a SeverityRule (Schedule.parse reads the CLI's strings), got {self.severity!r}")

    @classmethod
    def parse(cls, type: str, severity="3", frames: str = "all", cameras: str = "all", seed: int = 0,
              camera_names: Sequence[str] = NUSCENES_CAMERAS) -> "Schedule":
        """A schedule from the CLI's strings (forms in the module docstring); `severity` may also be a
        `SeverityRule` already made from a validated level (it is then taken as it is)."""
        rule = severity if isinstance(severity, SeverityRule) else SeverityRule.parse(severity)
        return cls(str(type).strip(), rule, FrameRule.parse(frames),
                   CameraRule.parse(cameras, camera_names), int(seed), tuple(camera_names))

    def describe(self) -> dict:
        """{"type", "severity", "cameras", "frames"} as strings that `parse` reads back."""
        return {"type": self.type, "severity": str(self.severity), "cameras": str(self.cameras),
                "frames": str(self.frames)}

    def record(self) -> dict:
        """The run record of metrics.json / grid.json (docs/interfaces.md §4): {"type", "severity" (the
        level as an int; a ramp as 'ramp:A:B'), "frames", "cameras" (a subset by camera name), "seed"}."""
        rule = self.severity
        cameras = self.cameras
        named = ",".join(self.camera_names[i] for i in cameras.indices) if cameras.kind == "subset" else str(cameras)
        return {"type": self.type, "severity": rule.start if rule.end is None else str(rule),
                "frames": str(self.frames), "cameras": named, "seed": int(self.seed)}

    def decide(self, scene_name: str, frame_index: int, camera_index: int, num_frames: int) -> Optional[int]:
        """The severity for this camera of this frame, or None where it stays clean."""
        if not 0 <= frame_index < num_frames:
            raise ValueError(f"frame_index {frame_index} outside 0..{num_frames - 1}")
        if not self.frames.selects(self.seed, scene_name, frame_index, num_frames):
            return None
        if camera_index not in self.cameras.chosen(self.seed, scene_name, frame_index, len(self.camera_names)):
            return None
        return self.severity.at(frame_index, num_frames)

    def type_for(self, scene_name: str, frame_index: int, camera_index: int) -> str:
        """The type applied there: the type itself, or a family member drawn uniformly."""
        members = self.members
        if len(members) == 1:
            return members[0]
        rng = _rng(_TYPE, self.seed, scene_name, frame_index, camera_index)
        return members[int(rng.integers(len(members)))]

    def hit(self, scene_name: str, frame_index: int, camera_index: int, num_frames: int) -> Optional[Hit]:
        """What falls on this camera of this frame (the fault, its level, its seed), or None where it stays
        clean: the one question `faults.apply_to_frame` asks."""
        level = self.decide(scene_name, frame_index, camera_index, num_frames)
        if level is None:
            return None
        return Hit(get(self.type_for(scene_name, frame_index, camera_index)), level,
                   self.pixel_seed(scene_name, frame_index, camera_index))

    def record_types(self) -> list[str]:
        """The record faults (timing / calibration: lag, extrinsic) this schedule can pick: they act on the
        records, not pixels."""
        return [name for name in self.members if get(name).stage == "records"]

    def has_record_faults(self) -> bool:
        return bool(self.record_types())

    def acts_on(self) -> set[str]:
        """What the types this schedule can pick change: a subset of base.ACTS_ON (pixels, timing, calibration)."""
        return {get(name).acts_on for name in self.members}

    def pixel_seed(self, scene_name: str, frame_index: int, camera_index: int) -> np.random.SeedSequence:
        """The seed of the corruption's own random draws there."""
        return pixel_seed_of(self.seed, scene_name, frame_index, camera_index)


def apply_schedule(images: list, schedule: Schedule, scene_name: str, frame_index: int, num_frames: int,
                   previous: Optional[list] = None) -> tuple[list, list]:
    """Corrupt one frame's camera images (CAMERAS order, uint8 BGR) as the schedule says: the pixel
    stage of `faults.apply_to_frame`.

    `previous` is the list of this stream's images as delivered at the previous frame (None at a
    scene's first frame). Returns (images, corrupted): the delivered images (the input object where
    a camera stays clean) and, per camera, whether the delivered image differs from the input.
    Cameras the schedule gives a record fault (`lag`, `extrinsic`) are left as they are and flagged
    False here: those faults are applied to the records (`rctad.data.record_faults`) and the export,
    which report their own flags (`faults.record_faults`).
    """
    frame = Frame.of(scene_name, frame_index, num_frames, len(schedule.camera_names), images, previous)
    done = apply_to_frame(frame, schedule, ("pixels",))
    return done.images, done.corrupted
