"""`rctad drive`: every episode of a scenario set in closed loop with one planner, into a run directory.

Run directory (staged and moved into place when complete, one writer: rctad.utils.rundir):
    config.json      the request: planner, scenario file, episodes, corruption, render size, vehicle model
    episodes.jsonl   one row per episode (scores.py)
    summary.json     per scenario type and overall (scores.summarize), labelled "not in the paper"
    traces/NAME-SEED.json  the driven 10 Hz poses, the actor's, the plans and the collision (figures)
    frames/NAME-SEED.png   image planners: the six images it was given at the critical key frame
    timing.json      wall seconds and the CPU (the one file that differs between two identical runs)
Everything but timing.json is the same bytes for the same request (the loop is seeded and single-threaded).
"""
from __future__ import annotations

import json
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rctad.errors import UserError
from rctad.utils.io import atomic_write_json, atomic_write_text

PLANNERS = ("expert", "constant-velocity", "ego-mlp", "checkpoint")


@dataclass
class DriveRequest:
    planner: str                           # one of PLANNERS
    out: Path
    scenarios: str = "neuroncap"           # a shipped set's name or a .json file
    only: str | None = None                # comma list of scenario names or types
    seeds: int | None = None               # permutations per scenario (None: the file's)
    checkpoint: Path | None = None
    rca: bool | None = None                # checkpoint only: force routing on / off (None: as trained)
    corrupt: str | None = None
    severity: str | None = None
    frames: str = "all"
    cameras: str = "all"
    corruption_seed: int = 0
    dataroot: str | None = None            # ego-mlp: the set it is fitted on
    version: str | None = None
    overwrite: bool = False
    overrides: dict = field(default_factory=dict)


def check_request(req: DriveRequest):
    """Everything about the request that can be refused before a planner loads or the run is locked:
    (the episodes, built, so an actor off the map is refused here; the corruption schedule or None)."""
    from rctad.closedloop.episode import build_episode
    from rctad.closedloop.scenarios import load_scenarios, select
    from rctad.utils.rundir import check_run_target
    if req.planner not in PLANNERS:
        raise UserError(f"unknown planner '{req.planner}' (known: {', '.join(PLANNERS)})")
    if req.seeds is not None and req.seeds < 1:
        raise UserError(f"--seeds must be >= 1, got {req.seeds}")
    if req.rca is not None and req.planner != "checkpoint":
        raise UserError("--rca on|off switches a checkpoint's routing; the baselines have none")
    if req.planner == "ego-mlp" and not req.dataroot:
        raise UserError("--baseline ego-mlp fits on a set's train split: pass --dataroot (a `rctad synth` set)")
    specs = select(load_scenarios(req.scenarios), req.only)
    schedule = corruption_schedule(req)
    check_run_target(Path(req.out), req.overwrite)
    episodes = [build_episode(s, seed) for s in specs for seed in range(req.seeds or s.seeds)]
    return episodes, schedule


def corruption_schedule(req: DriveRequest):
    if req.corrupt is None:
        return None
    if req.planner != "checkpoint":
        raise UserError(f"--corrupt acts on camera images; the {req.planner} planner reads none")
    from rctad.corruptions.nuscenes_c import NuScenesCLevel
    from rctad.evaluation.grid_spec import grid_spec
    spec = grid_spec(req.corrupt, req.severity, frames=req.frames, cameras=req.cameras)
    conditions = spec.conditions()
    if len(conditions) != 1:
        raise UserError(f"rctad drive runs one corruption condition; '{req.corrupt}' --severity "
                        f"{req.severity or 3} names {len(conditions)}: pick one type and one severity")
    schedule = spec.schedule(*conditions[0], req.corruption_seed)
    if isinstance(schedule, NuScenesCLevel) or schedule.has_record_faults():
        raise UserError("rctad drive corrupts rendered pixels: nuScenes-C levels (stored JPEGs) and lag / "
                        "extrinsic (record faults) are not supported; use one of our pixel types")
    return schedule


def build_planner(req: DriveRequest):
    from rctad.closedloop.expert import ExpertPlanner
    from rctad.closedloop.planners import ConstantVelocityPlanner, fit_ego_mlp
    if req.planner == "expert":
        return ExpertPlanner()
    if req.planner == "constant-velocity":
        return ConstantVelocityPlanner()
    if req.planner == "ego-mlp":
        return fit_ego_mlp(req.dataroot, req.version, req.corruption_seed)
    from rctad.closedloop.model_planner import CheckpointPlanner
    overrides = dict(req.overrides)
    if req.rca is not None:
        overrides["rca.enabled"] = bool(req.rca)
    return CheckpointPlanner(Path(req.checkpoint), overrides)


def run_drive(req: DriveRequest, announce=print) -> dict:
    """Check, build the planner, drive every episode, write the run directory; returns summary.json's dict."""
    from rctad.utils.rundir import run_directory
    episodes, schedule = check_request(req)
    if req.planner in ("ego-mlp", "checkpoint"):   # torch only where a network plans
        import torch
        torch.manual_seed(0)
        torch.set_num_threads(1)
    planner = build_planner(req)
    t0 = time.monotonic()
    with run_directory(Path(req.out), req.overwrite) as tmp:
        rows, seconds = _drive_all(episodes, planner, schedule, tmp, announce)
        summary = _summary(req, planner, schedule, rows)
        atomic_write_json(tmp / "config.json", _config(req, planner, schedule, episodes))
        atomic_write_text(tmp / "episodes.jsonl", "".join(json.dumps(r, sort_keys=True) + "\n" for r in rows))
        atomic_write_json(tmp / "summary.json", summary)
        atomic_write_json(tmp / "timing.json", {"wall_s": round(time.monotonic() - t0, 2),
                                                "episode_s": seconds, "cpu": cpu_name(), "threads": 1})
    return summary


def _drive_all(episodes, planner, schedule, tmp: Path, announce):
    from rctad.closedloop.loop import drive_episode
    from rctad.closedloop.scores import episode_scores
    rows, seconds = [], {}
    (tmp / "traces").mkdir()
    for ep in episodes:
        t = time.monotonic()
        trace = drive_episode(ep, planner, schedule)
        row = episode_scores(ep, trace)
        rows.append(row)
        seconds[ep.name] = round(time.monotonic() - t, 2)
        atomic_write_json(tmp / "traces" / f"{ep.spec.name}-{ep.seed}.json", trace_record(ep, trace))
        if trace.frames:
            write_strip(tmp / "frames" / f"{ep.spec.name}-{ep.seed}.png", ep, trace)
        if announce is not None:
            announce(f"{ep.name}: score {row['ncap_score']:.2f}"
                     + (f", collision at {row['collision_time_s']} s ({row['impact_speed']:.1f} m/s)"
                        if row["collision"] else "") + f" [{seconds[ep.name]:.1f} s]")
    return rows, seconds


def trace_record(ep, trace) -> dict:
    from rctad.closedloop.vehicle import STEPS_PER_KEYFRAME
    a = ep.actors[0]
    n = len(trace.states)
    hit = trace.collision
    return {"episode": ep.name, "type": ep.spec.type, "location": ep.spec.location,
            "ego": np.round([[s.x, s.y, s.yaw, s.v] for s in trace.states], 4).tolist(),
            "actor": {"cls": a.cls, "wlh": np.round(a.wlh, 3).tolist(),
                      "poses": np.round(a.poses[:n], 4).tolist()},
            "route": np.round(ep.route.path.xy(np.arange(0.0, ep.route.path.length, 2.0)), 3).tolist(),
            "plans": np.round(np.array(trace.plans), 3).tolist(), "steps_per_keyframe": STEPS_PER_KEYFRAME,
            "collision": None if hit is None else {"step": hit.step, "xy": list(hit.xy),
                                                   "impact_speed": round(hit.impact_speed, 4)}}


def critical_keyframe(ep, trace) -> int:
    """The key frame of the critical moment: the last one before the collision, else the one at the
    scenario's time_to_collision (or the last driven)."""
    if trace.collision is not None:
        return max(trace.frames)
    return min(int(round(ep.spec.time_to_collision / 0.5)), max(trace.frames))


def write_strip(path: Path, ep, trace) -> None:
    """The six delivered camera images of the critical key frame, 3 x 2, as a PNG (RGB as drawn)."""
    import cv2
    from rctad.utils.io import atomic_write_bytes
    imgs = trace.frames[critical_keyframe(ep, trace)]
    strip = np.concatenate([np.concatenate(imgs[:3], axis=1), np.concatenate(imgs[3:], axis=1)], axis=0)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, cv2.imencode(".png", strip)[1].tobytes())


def _summary(req: DriveRequest, planner, schedule, rows: list[dict]) -> dict:
    from rctad.closedloop.scores import summarize
    return {"closed_loop": True, "not_in_paper": True, "planner": planner.name, "planner_inputs": planner.inputs,
            "scenarios": req.scenarios, "corruption": schedule.record() if schedule is not None else None,
            **summarize(rows),
            "score": "NeuroNCAP score: 5 without collision, else 4 max(0, 1 - v_impact / v_ref); "
                     "v_ref from the unreacting logged ego (docs/closed-loop.md)"}


def _config(req: DriveRequest, planner, schedule, episodes) -> dict:
    from rctad.closedloop import vehicle
    return {"planner": planner.name, "checkpoint": str(req.checkpoint) if req.checkpoint else None,
            "rca": req.rca, "scenarios": req.scenarios, "only": req.only,
            "episodes": [e.name for e in episodes], "corruption": schedule.record() if schedule is not None else None,
            "render_hw": list(getattr(planner, "hw", ())) or None,
            "network_hw": list(getattr(planner, "net_hw", ())) or None,
            "vehicle": {k: getattr(vehicle, k) for k in ("DT", "WHEELBASE", "MAX_STEER", "MAX_ACCEL", "MAX_BRAKE",
                                                          "LOOKAHEAD_MIN", "LOOKAHEAD_GAIN", "SPEED_GAIN",
                                                          "STANDING_RADIUS")}}


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"
