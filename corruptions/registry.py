"""The registry of corruption types, name and family lookup, and `corrupt`, the one single-image entry point.

Families group types: blur, occlusion, exposure, noise, sensor, weather, alignment (lag and extrinsic:
they act on frames and calibration, not pixels; `alignment`); `all` names every type.

A type is one row, a `base.CorruptionType`: the built-in rows are the family modules' `SPECS`
(one module per family, listed once in `_MODULES`); `register(row)` adds one more at run time. What
a row does to a frame in a stream (its pixels, or its records: timing, calibration) is
`faults.apply_to_frame`'s, from the row alone.
"""
from __future__ import annotations

from typing import Optional, Union

import numpy as np

from rctad.errors import UserError

from . import alignment, blur, exposure, noise, occlusion, sensor, weather
from .base import FAMILY_ORDER, SEVERITIES, CorruptionType, check_image

_MODULES = (blur, occlusion, exposure, noise, sensor, weather, alignment)   # each holds its family's rows (SPECS)
_ALL_SPECS = tuple(spec for module in _MODULES for spec in module.SPECS)

REGISTRY: dict[str, CorruptionType] = {
    spec.name: spec for fam in FAMILY_ORDER for spec in _ALL_SPECS if spec.family == fam
}
TYPES: dict[str, str] = {name: spec.family for name, spec in REGISTRY.items()}  # type -> family
FAMILIES: dict[str, tuple[str, ...]] = {
    fam: tuple(name for name, f in TYPES.items() if f == fam) for fam in FAMILY_ORDER
}


def register(row: CorruptionType) -> CorruptionType:
    """Add one type (a row) to REGISTRY, TYPES and FAMILIES (its family must be one of FAMILY_ORDER's);
    schedules, `rctad eval --corrupt`, the export and `corrupt` take it from there. Returns the row."""
    if not isinstance(row, CorruptionType):
        raise TypeError(f"a registry row is a CorruptionType, got {type(row).__name__}")
    if row.name in REGISTRY or row.name in FAMILIES or row.name == "all" or "," in row.name or ":" in row.name:
        raise ValueError(f"corruption type name {row.name!r} is taken or not a plain name")
    REGISTRY[row.name] = row
    TYPES[row.name] = row.family
    FAMILIES[row.family] = FAMILIES[row.family] + (row.name,)
    return row


def unregister(name: str) -> None:
    """Remove a type added by `register` (tests)."""
    row = REGISTRY.pop(name)
    del TYPES[name]
    FAMILIES[row.family] = tuple(n for n in FAMILIES[row.family] if n != name)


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
    delivered (used by `stuck`; ignored by the other types). Everything is checked here, once per
    call; a schedule's frames go through `faults.apply_to_frame`, whose levels were checked when the
    schedule was made.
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
    return spec.on_image(image, level, seed, previous)


def parameter_rows() -> list[tuple[str, str, str, list[str], str]]:
    """(name, family, unit, parameter at severities 1..5, summary) for every type, for listings."""
    def fmt(p) -> str:
        if isinstance(p, tuple):
            return "/".join(fmt(v) for v in p)
        if isinstance(p, float):
            return f"{p:.3g}"
        return str(p)
    return [(s.name, s.family, s.unit, [fmt(p) for p in s.params], s.summary) for s in REGISTRY.values()]
