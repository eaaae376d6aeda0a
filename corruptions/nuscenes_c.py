"""RoboBEV's nuScenes-C: its 8 corruption types, folder names, three levels and their parameters.

Sources (repository Daniel-xsy/RoboBEV; read, not copied):

- `docs/CREATE.md`: the levels of the published set, as integer severities 1..5 of each type:
  CameraCrash 2/4/5, FrameLost 2/4/5, MotionBlur 2/4/5, ColorQuant 1/2/3, Brightness 2/4/5,
  LowLight 2/3/4, Fog 2/4/5, Snow 1/2/3 for easy / mid / hard.
- `corruptions/tools/generate_dataset.py` and `.../datasets/pipelines/custom_loading.py`: the layout
  `<root>/<Type>/<easy|mid|hard>/<CAM_X>/<file name>` (the camera folder is the last folder of the
  image's nuScenes path), images written with `mmcv.imwrite` (JPEG).
- `corruptions/project/mmdet3d_plugin/corruptions.py`: what a severity s means.
  CameraCrash: `np.random.choice([0..5], size=s)` camera indices, drawn *with replacement* once for
  the whole run, so the same (at most s distinct) cameras are black in every frame of every scene.
  FrameLost: each camera of each frame black with probability s / 6, independently.
  ColorQuant: posterize to 5 - s bits. LowLight: c = [.6 .5 .4 .3 .2][s] (indexed by s, not s - 1),
  Poisson photons 10 * [60 25 12 5 3][s], Gaussian sigma .1 * [.08 .12 .18 .26 .38][s].
  MotionBlur, Brightness, Fog, Snow: `imagecorruptions` at severity s, whose tables
  (bethgelab/imagecorruptions `imagecorruptions/corruptions.py`) are used as printed there.

`LEVELS` below pins those values (tests/corruptions/test_nuscenes_c.py checks each one); the functions are
ours (`robobev`). None of this changes the registry's own types or severities 1..5.

`NuScenesCLevel` is one type at one level with a seed, validated once: what the export writes into
`<Type>/<level>` and what `rctad eval --corrupt Fog --severity mid` applies in the loader (on the
stored image, then the export's JPEG encode and decode; `rctad.data.stored_corrupt`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Optional

import numpy as np

from rctad.errors import UserError

from . import robobev

LEVEL_NAMES = ("easy", "mid", "hard")
NUM_CAMERAS = 6
ALL_NAME = "nuscenes-c"   # all 8 types, in `--type` / `--corrupt`


@dataclass(frozen=True)
class NuScenesCType:
    """One nuScenes-C type: its folder name, RoboBEV severity per level and our function's parameter."""

    folder: str                      # RoboBEV's class and folder name, e.g. "MotionBlur"
    fn: Callable                     # robobev function: fn(image, param, rng, previous) -> image
    severities: tuple                # RoboBEV's integer severity at easy, mid, hard (docs/CREATE.md)
    params: tuple                    # the parameter handed to `fn` at easy, mid, hard
    rule: str = "pixels"             # "pixels" (every camera, every frame) | "crash" | "lost"
    our_type: str = ""               # the registry type of the same name (for the docs' mapping)
    note: str = ""

    def param(self, level: str) -> Any:
        return self.params[level_index(level)]


def _ic_motion(s: int) -> tuple:   # imagecorruptions motion_blur: (radius, sigma)
    return ((10, 3), (15, 5), (15, 8), (15, 12), (20, 15))[s - 1]


def _ic_fog(s: int) -> tuple:      # imagecorruptions fog: (c, wibble decay)
    return ((1.5, 2), (2.0, 2), (2.5, 1.7), (2.5, 1.5), (3.0, 1.4))[s - 1]


def _ic_snow(s: int) -> tuple:     # imagecorruptions snow: (mean, sd, zoom, threshold, radius, sigma, keep)
    return ((0.1, 0.3, 3, 0.5, 10, 4, 0.8), (0.2, 0.3, 2, 0.5, 12, 4, 0.7), (0.55, 0.3, 4, 0.9, 12, 8, 0.7),
            (0.55, 0.3, 4.5, 0.85, 12, 8, 0.65), (0.55, 0.3, 2.5, 0.85, 12, 12, 0.55))[s - 1]


def _ic_brightness(s: int) -> float:
    return (.1, .2, .3, .4, .5)[s - 1]


def _robobev_low_light(s: int) -> tuple:   # indexed by s itself (RoboBEV's code), not s - 1
    return ((0.60, 0.50, 0.40, 0.30, 0.20)[s], 10 * (60, 25, 12, 5, 3)[s], 0.1 * (.08, .12, .18, .26, .38)[s])


def _make(folder, fn, severities, to_param, **kw) -> NuScenesCType:
    return NuScenesCType(folder, fn, tuple(severities), tuple(to_param(s) for s in severities), **kw)


LEVELS: dict[str, NuScenesCType] = {t.folder: t for t in (
    _make("CameraCrash", robobev.black, (2, 4, 5), lambda s: s, rule="crash", our_type="camera_crash",
          note="s camera indices drawn with replacement once per export; those cameras black in every frame"),
    _make("FrameLost", robobev.lost, (2, 4, 5), lambda s: s / 6, rule="lost", our_type="frame_lost",
          note="each camera of each frame black with p = s/6"),
    _make("MotionBlur", robobev.motion_blur, (2, 4, 5), _ic_motion, our_type="motion_blur",
          note="imagecorruptions (radius, sigma) px, angle U(-45, 45)"),
    _make("ColorQuant", robobev.posterize, (1, 2, 3), lambda s: 5 - s, our_type="color_quant",
          note="bits kept per channel"),
    _make("Brightness", robobev.brightness, (2, 4, 5), _ic_brightness, our_type="brightness",
          note="HSV V shift"),
    _make("LowLight", robobev.low_light, (2, 3, 4), _robobev_low_light, our_type="low_light",
          note="(c, Poisson photons, Gaussian sigma)"),
    _make("Fog", robobev.fog, (2, 4, 5), _ic_fog, our_type="fog", note="imagecorruptions (c, wibble decay)"),
    _make("Snow", robobev.snow, (1, 2, 3), _ic_snow, our_type="snow",
          note="imagecorruptions (mean, sd, zoom, threshold, radius, sigma, keep)"),
)}
FOLDERS = tuple(LEVELS)


def level_index(level: str) -> int:
    if level not in LEVEL_NAMES:
        raise UserError(f"nuScenes-C severity {level!r} is not valid; use one of {', '.join(LEVEL_NAMES)}")
    return LEVEL_NAMES.index(level)


def get(folder: str) -> NuScenesCType:
    if folder not in LEVELS:
        raise UserError(f"unknown nuScenes-C type {folder!r}; valid: {', '.join(FOLDERS)}")
    return LEVELS[folder]


def crashed_cameras(folder: str, level: str, seed: int) -> frozenset:
    """Camera Crash's cameras for one export: RoboBEV's s draws with replacement, from our seed."""
    spec = get(folder)
    s = spec.severities[level_index(level)]
    rng = np.random.default_rng(np.random.SeedSequence([7, int(seed), level_index(level)]))
    return frozenset(int(i) for i in rng.choice(NUM_CAMERAS, size=s, replace=True))


def types_named(corrupt: str) -> Optional[list[str]]:
    """The nuScenes-C types a `--corrupt` list names (`nuscenes-c` for all 8; a part may carry
    `:LEVEL`), None when it names none of them; UserError when it mixes them with our types."""
    parts = [p.strip().partition(":")[0].strip() for p in str(corrupt).split(",") if p.strip()]
    ours = [p for p in parts if p != ALL_NAME and p not in LEVELS]
    if len(ours) == len(parts):
        return None
    if ours:
        from .registry import resolve
        resolve(",".join(ours))   # an unknown name is named as such
        raise UserError(f"do not mix nuScenes-C types ({', '.join(FOLDERS)}) with our types ({', '.join(ours)}) "
                        f"in one --corrupt: their severities differ (easy / mid / hard vs 1..5); run them apart")
    return [f for p in parts for f in (FOLDERS if p == ALL_NAME else [p])]


@dataclass(frozen=True)
class NuScenesCLevel:
    """One nuScenes-C type at one level with the export's seed (module docstring), checked on creation."""

    type: str         # RoboBEV's folder name, e.g. "Fog"
    level: str        # easy | mid | hard
    seed: int = 0

    def __post_init__(self) -> None:
        get(self.type)
        level_index(self.level)
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise UserError(f"seed must be a non-negative integer, got {self.seed!r}")

    @property
    def severity(self) -> int:
        """RoboBEV's integer severity of this level (docs/CREATE.md), e.g. Fog mid = 4."""
        return get(self.type).severities[level_index(self.level)]

    def record(self) -> dict:
        """The run record of metrics.json / grid.json: that of `rctad eval --images-from` on the level
        folder the export writes with this seed (`images_from.level_record`), less `images_from`."""
        return {"type": self.type, "severity": self.severity, "level": self.level, "seed": int(self.seed)}
