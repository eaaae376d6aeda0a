"""One figure per closed-loop scenario type: for each drive run, the first episode of that type in the
road's frame (the route grey, the driven rear-axle path, the injected actor's path dashed with its box
at the end, the collision point as a cross)."""
from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rctad.reports.figure_files import Figure, save  # noqa: E402
from rctad.synth.collide import footprints  # noqa: E402


def _first_trace(run: Path, kind: str) -> dict | None:
    for p in sorted((run / "traces").glob("*.json")):
        t = json.loads(p.read_text())
        if t.get("type") == kind:
            return t
    return None


def _draw(ax, trace: dict, label: str) -> float:
    """Draw one episode; returns how far (m) its car got along the start heading."""
    ego, actor = np.asarray(trace["ego"]), np.asarray(trace["actor"]["poses"])
    origin, yaw = ego[0, :2], ego[0, 2]
    rot = np.array([[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]])

    def local(xy):
        return (np.asarray(xy)[..., :2] - origin) @ rot.T
    ax.plot(*local(trace["route"]).T, color="0.8", lw=6, zorder=0)
    ax.plot(*local(ego).T, lw=1.5, label=label)
    ax.plot(*local(actor).T, "--", color="tab:red", lw=1)
    box = footprints(actor[-1:], trace["actor"]["wlh"][:2])[0]
    ax.fill(*local(box).T, color="tab:red", alpha=0.3)
    if trace.get("collision"):
        ax.plot(*local(np.array([trace["collision"]["xy"]])).T, "kx", ms=9, mew=2)
    return float(local(ego)[:, 0].max())


def closed_loop_figures(runs: list[Path], fig_dir: Path) -> list[Figure]:
    kinds = sorted({json.loads(p.read_text()).get("type") for r in runs for p in (r / "traces").glob("*.json")})
    out: list[Figure] = []
    for kind in kinds:
        fig, ax = plt.subplots(figsize=(8, 3.5))
        reach = 20.0
        for run in runs:
            trace = _first_trace(run, kind)
            if trace is not None:
                reach = max(reach, _draw(ax, trace, f"{run.name}: {trace['episode']}"))
        ax.set_xlim(-5.0, reach + 10.0)
        ax.set_ylim(-25.0 if kind == "side" else -10.0, 10.0)
        ax.set_aspect("equal")
        ax.set_xlabel("m along the start heading")
        ax.set_ylabel("m left")
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.3), ncol=2)
        png = save(fig, fig_dir / f"closed_loop_{kind}.png")
        out.append((f"Closed loop: {kind}", png, f"Driven paths (start at the origin), the {kind} actor (red, "
                    "dashed; its box at the end), collision points (x). Not in the paper."))
    return out
