"""Named frame subsets for scoring planning: `hard` (where an ego-status planner cannot be right) and
the reacting world's events (`event:yield`, ...), on any nuScenes-format dataroot.

The hard rule (ours, after NAVSIM's: its splits drop the frames where constant velocity already drives
well) needs only the GT ego poses, so it is the same on the synthetic set and on real nuScenes: a
frame is hard when it has a full 3 s future and a past frame, and the constant-velocity plan of
the evaluation (planning.constant_velocity_plan: the last half second's displacement repeated) is
more than HARD_CV_L2_3S metres from the GT ego position at 3 s: the error of a steady 1 m/s^2 change
of speed over the horizon (0.5 a t^2), or of as large a turn. Braking for a lead, yielding, moving
off again and turns do that; cruising does not. The threshold was fixed before any measurement.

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

HARD_CV_L2_3S = 4.5           # m: 0.5 * 1 m/s^2 * (3 s)^2


def cv_error_3s(record: SampleRecord) -> float | None:
    """Constant velocity's L2 at 3 s for one frame (None without a full future or a past frame)."""
    from rctad.evaluation.planning import constant_velocity_plan
    if not bool(np.all(record.ego_future_mask)) or not bool(record.ego_history_mask[-1:].all()):
        return None
    cv = constant_velocity_plan(record.ego_history, record.ego_history_mask, len(record.ego_future))
    return float(np.linalg.norm(cv[-1] - record.ego_future[-1]))


def hard_frames(records: Sequence[SampleRecord]) -> set[str]:
    """Sample tokens of the hard frames (module doc)."""
    out = set()
    for r in records:
        err = cv_error_3s(r)
        if err is not None and err > HARD_CV_L2_3S:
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
