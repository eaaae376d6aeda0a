"""The registry of corruption types, name and family lookup, and `corrupt`, the one entry point.

Families group types: blur, occlusion, exposure, noise, sensor, weather, alignment (lag and extrinsic:
they act on frames and calibration, not pixels; `alignment`); `all` names every type.
"""
from __future__ import annotations

from typing import Optional, Union

import numpy as np

from rctad.errors import UserError

from . import alignment, blur, exposure, noise, occlusion, sensor, weather
from .base import FAMILY_ORDER, SEVERITIES, CorruptionType, check_image

_ALL_SPECS = blur.SPECS + occlusion.SPECS + exposure.SPECS + noise.SPECS + sensor.SPECS + weather.SPECS + alignment.SPECS

REGISTRY: dict[str, CorruptionType] = {
    spec.name: spec for fam in FAMILY_ORDER for spec in _ALL_SPECS if spec.family == fam
}
TYPES: dict[str, str] = {name: spec.family for name, spec in REGISTRY.items()}  # type -> family
FAMILIES: dict[str, tuple[str, ...]] = {
    fam: tuple(name for name, f in TYPES.items() if f == fam) for fam in FAMILY_ORDER
}


def _valid_names() -> str:
    return (f"families: {', '.join(FAMILIES)}; types: {', '.join(TYPES)}; or 'all'")


def resolve(name_or_family: str) -> list[str]:
    """Type names meant by a type, a family, `all`, or a comma-separated list of those (in order)."""
    names: list[str] = []
    for part in (p.strip() for p in str(name_or_family).split(",")):
        if part == "all":
            found = list(TYPES)
        elif part in FAMILIES:
            found = list(FAMILIES[part])
        elif part in TYPES:
            found = [part]
        else:
            raise UserError(f"unknown corruption {part!r}; valid: {_valid_names()}")
        names += [n for n in found if n not in names]
    return names


def check_severity(severity) -> int:
    """The severity as an int, or UserError unless it is one of 1..5."""
    if isinstance(severity, (bool, np.bool_)) or not isinstance(severity, (int, np.integer)) \
            or int(severity) not in SEVERITIES:
        raise UserError(f"severity {severity!r} is not valid; use one of {', '.join(map(str, SEVERITIES))}")
    return int(severity)


def get(name: str) -> CorruptionType:
    """The registered type of that exact name (UserError listing the valid names otherwise)."""
    if name not in REGISTRY:
        raise UserError(f"unknown corruption type {name!r}; valid types: {', '.join(TYPES)} "
                        f"(families {', '.join(FAMILIES)} are accepted by resolve and schedules)")
    return REGISTRY[name]


def corrupt(image: np.ndarray, name: str, severity: int, *, seed: Union[int, np.random.SeedSequence] = 0,
            previous: Optional[np.ndarray] = None) -> np.ndarray:
    """Apply corruption type `name` at `severity` (1..5) to a uint8 (H, W, 3) BGR image.

    Returns a new array of the same shape and dtype; `image` is not modified. The result depends
    only on (image, name, severity, seed, previous). `previous` is the stream's previous frame as
    delivered (used by `stuck`; ignored by the other types).
    """
    spec = get(name)
    level = check_severity(severity)
    check_image(image)
    if previous is not None:
        check_image(previous, "previous")
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer, np.random.SeedSequence)):
        raise UserError(f"seed must be a non-negative integer, got {seed!r}")
    if not isinstance(seed, np.random.SeedSequence) and seed < 0:
        raise UserError(f"seed must be a non-negative integer, got {seed}")
    rng = np.random.default_rng(seed)
    out = spec.fn(np.ascontiguousarray(image), spec.params[level - 1], rng, previous)
    assert out.shape == image.shape and out.dtype == np.uint8, (name, out.shape, out.dtype)
    return out


def parameter_rows() -> list[tuple[str, str, str, list[str], str]]:
    """(name, family, unit, parameter at severities 1..5, summary) for every type, for listings."""
    def fmt(p) -> str:
        if isinstance(p, tuple):
            return "/".join(fmt(v) for v in p)
        if isinstance(p, float):
            return f"{p:.3g}"
        return str(p)
    return [(s.name, s.family, s.unit, [fmt(p) for p in s.params], s.summary) for s in REGISTRY.values()]
