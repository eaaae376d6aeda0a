"""What a command line asks of the corruption suite, parsed once: `--severity 3`, `1,3,5` or `all`
becomes a tuple of ints in SEVERITIES (the one source of the valid levels)."""
from __future__ import annotations

from rctad.errors import UserError

from .base import SEVERITIES


def parse_severities(text: str) -> tuple[int, ...]:
    """'3' | '1,3,5' | 'all' -> severities in SEVERITIES; anything else is one clear UserError."""
    if text.strip().lower() == "all":
        return tuple(SEVERITIES)
    try:
        values = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        values = ()
    if not values or any(v not in SEVERITIES for v in values):
        levels = f"{SEVERITIES[0]}..{SEVERITIES[-1]}"
        ramp = " (a ramp:A:B schedule is `rctad corrupt export`'s)" if text.strip().startswith("ramp:") else ""
        raise UserError(f"--severity must be {levels}, a list like 1,3,5, or 'all'; got '{text}'{ramp}")
    return values
