"""The closed-loop section of the report: `rctad drive` run directories (summary.json with
"closed_loop": true) as one table per run set, and a figure per scenario type (the driven paths, the
injected actor, the collision points, and the camera strip an image planner saw at the critical
moment). Not in the paper: the paper is open loop only (its Section V names closed loop as future work)."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

import pandas as pd

from rctad.reports.render import markdown_table
from rctad.reports.runs import discover_runs

NEURONCAP_UNIAD = ("NeuroNCAP's published UniAD: 2.111 overall (stationary 3.50, frontal 1.17, side 1.67), "
                   "collisions in 60.4 % of runs, on NeRF renderings of nuScenes: another world, not comparable")


def is_drive_run(path: Path) -> bool:
    try:
        return bool(json.loads((path / "summary.json").read_text()).get("closed_loop"))
    except (OSError, ValueError, AttributeError):
        return False


def split_closed_loop(paths: list[Path]) -> tuple[list[Path], list[Path]]:
    """(drive runs, every other path): a path that is a drive run, or the drive runs directly inside a
    folder; a folder that holds drive runs and no other run leaves the other list."""
    drives, others = [], []
    for p in map(Path, paths):
        if is_drive_run(p):
            drives.append(p)
            continue
        inside = sorted(c for c in p.iterdir() if c.is_dir() and is_drive_run(c)) if p.is_dir() else []
        drives += inside
        if not inside or discover_runs(p):
            others.append(p)
    return drives, others


def _row_label(summary: dict) -> tuple[str, str]:
    c = summary.get("corruption")
    corr = "clean" if not c else f"{c.get('type')} s{c.get('severity')} frames {c.get('frames')}"
    return summary.get("planner", "?"), corr


def closed_loop_table(runs: list[Path]) -> pd.DataFrame:
    rows = []
    for path in runs:
        s = json.loads((path / "summary.json").read_text())
        planner, corr = _row_label(s)
        for kind, r in [*s["per_type"].items(), ("overall", s["overall"])]:
            rows.append({"Run": path.name, "Planner": planner, "Corruption": corr, "Type": kind,
                         "Episodes": r["episodes"], "NCAP score": r["ncap_score"],
                         "Collision %": 100 * r["collision_rate"], "Progress": r["route_progress"],
                         "DAC %": 100 * r["dac_rate"], "Lane keeping": r["lane_keeping"],
                         "Comfort %": 100 * r["comfort_rate"]})
    return pd.DataFrame(rows, dtype=object)


FORMATS = {"NCAP score": ".2f", "Collision %": ".1f", "Progress": ".2f", "DAC %": ".1f",
           "Lane keeping": ".2f", "Comfort %": ".1f"}


def closed_loop_section(runs: list[Path], fig_dir: Path, link: Callable[[Path], str]) -> str:
    if not runs:
        return ""
    lines = ["## Closed loop (not in the paper)", "",
             "`rctad drive` runs: NeuroNCAP-style safety-critical scenarios on the synthetic world, the car's "
             "own plans deciding what it sees next (docs/closed-loop.md). NCAP score: 5 without a collision, "
             "else 4 max(0, 1 - v_impact / v_ref), v_ref the impact speed of the unreacting logged ego; overall "
             "= the mean of the scenario types, as NeuroNCAP averages.", "",
             markdown_table(closed_loop_table(runs), FORMATS), "", f"Reference only: {NEURONCAP_UNIAD}.", ""]
    try:
        from rctad.reports.fig_closed_loop import closed_loop_figures
        for title, png, caption in closed_loop_figures(runs, fig_dir):
            lines += [f"### {title}", "", f"![{title}]({link(png)})", "", caption, ""]
    except Exception as err:   # a figure never stops the report
        lines += [f"Closed-loop figures not drawn: {type(err).__name__}: {err}", ""]
    for path in runs:
        for png in first_strip_per_type(path):
            lines += [f"Cameras given to {path.name} at the critical moment of {png.stem} (CAM_FRONT, "
                      f"CAM_FRONT_RIGHT, CAM_BACK_RIGHT / CAM_BACK, CAM_BACK_LEFT, CAM_FRONT_LEFT):", "",
                      f"![{path.name} {png.stem}]({link(png)})", ""]
    return "\n".join(lines)


def first_strip_per_type(run: Path) -> list[Path]:
    """frames/NAME-SEED.png of the first episode of each scenario type (image planners write them)."""
    seen, out = set(), []
    for png in sorted((run / "frames").glob("*.png")) if (run / "frames").is_dir() else []:
        trace = run / "traces" / f"{png.stem}.json"
        kind = json.loads(trace.read_text()).get("type") if trace.is_file() else png.stem
        if kind not in seen:
            seen.add(kind)
            out.append(png)
    return out
