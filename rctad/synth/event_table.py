"""The sidecar table of the reacting world: why each key frame is what it is.

`<version>/rctad_events.json` sits beside the devkit's 13 tables (the devkit reads only its own, so
it loads the set unmodified): one row per key frame with its sample token, the event in progress
(EVENTS: free, turn, follow, stop-for-lead, yield, obstacle, pass, cut-in, pull-out), the instance
token and category of the agent that causes it ("" for none), the bumper-to-bumper distance to it
along the ego's path (m, None when not following anything), how many lidar points that agent has
in the frame (so a reader can check it was seen) and the ego's speed.
"""
from __future__ import annotations

import json
from pathlib import Path

from rctad.errors import UserError

EVENTS_FILE = "rctad_events.json"
EVENTS = ("free", "turn", "follow", "stop-for-lead", "yield", "obstacle", "pass", "cut-in", "pull-out")


def event_rows(scenes, results: list[dict], seed: int) -> list[dict]:
    from rctad.synth.tables import annotated, token
    rows = []
    for si, (sc, res) in enumerate(zip(scenes, results)):
        ann = set(annotated(sc))
        for k, ev in enumerate(sc.events):
            cause = ev["cause"]
            known = cause >= 0 and cause in ann
            rows.append({
                "sample_token": token(seed, "sample", si, k), "scene_name": sc.name, "frame": k,
                "event": ev["event"],
                "cause_instance_token": token(seed, "instance", si, cause) if known else "",
                "cause_category": sc.agents[cause].category if known else "",
                "distance_m": ev["distance"],
                "cause_lidar_points": int(res["counts"][k, cause]) if known else 0,
                "ego_speed": round(float(sc.ego_speed[k]), 3),
            })
    return rows


def read_event_table(dataroot: str | Path, version: str) -> list[dict] | None:
    """The sidecar's rows (None when the set has none); UserError when unreadable or not this dataroot's
    (a row whose sample token is not in the dataroot's sample table, or a token twice)."""
    path = Path(dataroot) / version / EVENTS_FILE
    if not path.is_file():
        return None
    try:
        rows = json.loads(path.read_text())
        tokens = [r["sample_token"] for r in rows]
        events = [r["event"] for r in rows]
    except (ValueError, TypeError, KeyError) as e:
        raise UserError(f"event table '{path}' is not a list of rows with sample_token and event ({e}); "
                        f"write the set again with `rctad synth`") from None
    known = {s["token"] for s in json.loads((Path(dataroot) / version / "sample.json").read_text())}
    unknown = set(tokens) - known
    if unknown or len(set(tokens)) != len(tokens) or not set(events) <= set(EVENTS):
        raise UserError(f"event table '{path}' does not match the dataroot ({len(unknown)} unknown sample tokens, "
                        f"{len(tokens) - len(set(tokens))} repeated); write the set again with `rctad synth`")
    return rows
