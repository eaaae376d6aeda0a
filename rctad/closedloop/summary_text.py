"""`rctad drive`'s argument choices and its printed summary (no logic in cli/)."""
from __future__ import annotations

from pathlib import Path

from rctad.errors import UserError

BASELINES = ("constant-velocity", "ego-mlp")


def planner_choice(checkpoint: str | None, expert: bool, baseline: str | None) -> tuple[str, Path | None]:
    """Exactly one of --checkpoint / --expert / --baseline -> (planner kind, checkpoint path or None)."""
    given = [n for n, v in (("--checkpoint", checkpoint), ("--expert", expert), ("--baseline", baseline)) if v]
    if len(given) != 1:
        raise UserError("pass exactly one of --checkpoint NAME|PATH, --expert, --baseline constant-velocity|ego-mlp"
                        + (f" (got {', '.join(given)})" if given else ""))
    if expert:
        return "expert", None
    if baseline is not None:
        if baseline not in BASELINES:
            raise UserError(f"unknown baseline '{baseline}' (known: {', '.join(BASELINES)})")
        return baseline, None
    from rctad.evaluation.request import check_checkpoint_arg
    return "checkpoint", check_checkpoint_arg(checkpoint, announce=None)


def rca_switch(value: str | None) -> bool | None:
    if value is None:
        return None
    if value not in ("on", "off"):
        raise UserError(f"--rca takes on or off, got '{value}'")
    return value == "on"


def format_summary(summary: dict) -> str:
    lines = [f"closed loop ({summary['planner']}; not in the paper)",
             f"{'type':<12}{'episodes':>9}{'NCAP':>7}{'coll %':>8}{'progress':>10}{'DAC %':>7}{'comfort %':>10}"]
    rows = list(summary["per_type"].items()) + [("overall", summary["overall"])]
    for name, r in rows:
        lines.append(f"{name:<12}{r['episodes']:>9}{r['ncap_score']:>7.2f}{100 * r['collision_rate']:>8.1f}"
                     f"{r['route_progress']:>10.2f}{100 * r['dac_rate']:>7.1f}{100 * r['comfort_rate']:>10.1f}")
    return "\n".join(lines)
