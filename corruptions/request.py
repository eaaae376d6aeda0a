"""What a command line asks of the corruption suite, parsed once: `--severity 3`, `1,3,5` or `all`
becomes a tuple of ints in SEVERITIES (the one source of the valid levels; `rctad ablate`'s single
level goes through the same reader, `parse_severity`); for RoboBEV's nuScenes-C
types `easy`, `mid,hard` or `all` becomes a tuple of names in `nuscenes_c.LEVEL_NAMES`."""
from __future__ import annotations

from rctad.errors import UserError

from .base import SEVERITIES
from .nuscenes_c import LEVEL_NAMES


def _levels(text: str) -> tuple[int, ...] | None:
    """'3' | '1,3,5' | 'all' -> levels of SEVERITIES, or None where the text is none of those forms."""
    if text.strip().lower() == "all":
        return tuple(SEVERITIES)
    try:
        values = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        return None
    return values if values and all(v in SEVERITIES for v in values) else None


def _ramp_note(text: str) -> str:
    return " (a ramp:A:B schedule is `rctad corrupt export`'s)" if text.strip().startswith("ramp:") else ""


def parse_severities(text: str) -> tuple[int, ...]:
    """'3' | '1,3,5' | 'all' -> severities in SEVERITIES; anything else is one clear UserError."""
    values = _levels(text)
    if values is None:
        levels = f"{SEVERITIES[0]}..{SEVERITIES[-1]}"
        raise UserError(f"--severity must be {levels}, a list like 1,3,5, or 'all'; got '{text}'{_ramp_note(text)}")
    return values


def parse_severity(text: str) -> int:
    """'3' -> 3: the one level of a command that runs one condition (`rctad ablate --severity`), read by
    the same parser as `parse_severities` (`rctad eval`); a list, 'all' or anything else is one UserError."""
    values = _levels(str(text))
    if values is None or len(values) != 1:
        raise UserError(f"--severity must be one level {SEVERITIES[0]}..{SEVERITIES[-1]} here; got '{text}'"
                        f"{_ramp_note(str(text))}")
    return values[0]


def parse_levels(text: str) -> tuple[str, ...]:
    """'mid' | 'easy,hard' | 'all' -> nuScenes-C levels in LEVEL_NAMES order of mention; else one UserError."""
    if text.strip().lower() == "all":
        return tuple(LEVEL_NAMES)
    values = tuple(dict.fromkeys(x.strip().lower() for x in text.split(",") if x.strip()))
    if not values or any(v not in LEVEL_NAMES for v in values):
        raise UserError(f"--severity of a nuScenes-C type must be {', '.join(LEVEL_NAMES)}, a list like easy,hard, "
                        f"or 'all'; got '{text}' (1..5 are the levels of our own types)")
    return values
