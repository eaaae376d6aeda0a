"""Named frame subsets for scoring planning: `hard` (where an ego-status planner cannot be right) and
the reacting world's events (`event:yield`, ...), on any nuScenes-format dataroot.

The hard rule (ours, after NAVSIM's: its splits drop the frames where constant velocity already drives
well) needs only the GT ego poses, so it is the same on the synthetic set and on real nuScenes. Ego
status (position, velocity, acceleration) predicts the future by continuing the motion; a frame is
hard when it has a full 3 s future and two past frames, and neither way of continuing it lands
within HARD_L2_3S of the GT ego position at 3 s:
- constant velocity (the evaluation's baseline, planning.constant_velocity_plan: the last half
  second's displacement repeated), and
- constant acceleration (the last two half-second displacements' change kept, the speed never
  reversing: `constant_acceleration_plan`).
So braking that has already begun, which an ego-status planner reads from the acceleration, is not
hard; the onsets are (braking for a lead or a crosser, moving off, a lane change, a turn's start).
HARD_L2_3S was set on the training split's counts (val never looked at), see docs/protocols.md.

Event subsets read the synthetic set's sidecar table (rctad/synth/event_table.py), which must
belong to the dataroot (every row's sample token in its sample table).
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from rctad.data.records import SampleRecord
from rctad.errors import UserError
from rctad.synth.event_table import EVENTS, EVENTS_FILE, read_event_table

HARD_L2_3S = 3.0              # m: set on the training split (docs/protocols.md, "The hard split")


def constant_acceleration_plan(history: np.ndarray, steps: int = 6) -> np.ndarray:
    """(T_p2p >= 2, 2) past ego positions (oldest first, the current frame's (0, 0) not included) ->
    (steps, 2): velocity and acceleration per half second from the last two displacements, kept; a
    step whose velocity would point backwards stops instead (no reversing)."""
    p1, p2 = np.asarray(history[-1], float), np.asarray(history[-2], float)
    v = -p1                                            # displacement per step into (0, 0)
    a = -2.0 * p1 + p2                                 # its change per step
    out, pos = [], np.zeros(2)
    for j in range(1, steps + 1):
        vj = v + a * j
        if float(vj @ v) <= 0.0:
            vj = np.zeros(2)
        pos = pos + vj
        out.append(pos.copy())
    return np.array(out)


def continuation_errors_3s(record: SampleRecord) -> tuple[float, float] | None:
    """(constant velocity's, constant acceleration's) L2 at 3 s; None without a full future or two past
    frames."""
    from rctad.evaluation.planning import constant_velocity_plan
    if not bool(np.all(record.ego_future_mask)) or not bool(record.ego_history_mask[-2:].all()):
        return None
    n, gt = len(record.ego_future), record.ego_future[-1]
    cv = constant_velocity_plan(record.ego_history, record.ego_history_mask, n)
    ca = constant_acceleration_plan(record.ego_history, n)
    return float(np.linalg.norm(cv[-1] - gt)), float(np.linalg.norm(ca[-1] - gt))


def hard_frames(records: Sequence[SampleRecord], threshold: float = HARD_L2_3S) -> set[str]:
    """Sample tokens of the hard frames (module doc)."""
    out = set()
    for r in records:
        errs = continuation_errors_3s(r)
        if errs is not None and min(errs) > threshold:
            out.add(r.token)
    return out


def check_subset_name(name: str | None) -> str | None:
    """`--subset` as typed, refused (UserError) unless all, hard or event:EVENT; before any work."""
    if name in (None, "all"):
        return None
    if name == "hard" or (name.startswith("event:") and name.split(":", 1)[1] in EVENTS):
        return name
    if name.startswith("event:"):
        raise UserError(f"unknown event '{name[6:]}' in --subset; choose one of {', '.join(EVENTS)}")
    raise UserError(f"unknown --subset '{name}'; choose all, hard or event:NAME (e.g. event:yield)")


def frame_subset(name: str | None, records: Sequence[SampleRecord], dataroot: str | Path,
                 version: str) -> set[str] | None:
    """The sample tokens of subset `name` among `records` (None: all frames)."""
    name = check_subset_name(name)
    if name is None:
        return None
    if name == "hard":
        return hard_frames(records)
    event = name.split(":", 1)[1]
    rows = read_event_table(dataroot, version)
    if rows is None:
        raise UserError(f"--subset {name} needs the event table of a set written by `rctad synth` "
                        f"({Path(dataroot) / version / EVENTS_FILE} is absent); use --subset hard on other data")
    wanted = {r["sample_token"] for r in rows if r["event"] == event}
    return wanted & {r.token for r in records}


def subset_block(name: str | None, records: Sequence[SampleRecord], plans: dict, dataroot, version: str,
                 planning_protocol: str) -> dict | None:
    """metrics.json "subset" block: the planning metrics (our ego-frame protocol, with the
    constant-velocity baseline) on the subset's frames only."""
    tokens = frame_subset(name, records, dataroot, version)
    if tokens is None:
        return None
    from rctad.evaluation import planning
    chosen = [r for r in records if r.token in tokens]
    block = {"name": name, "frames": len(chosen), "of": len(records)}
    if chosen and plans:
        block["planning"] = planning.evaluate_planning(chosen, plans, planning_protocol).to_dict()
    return block
