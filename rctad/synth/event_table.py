"""The sidecar table of the reacting world: why each key frame is what it is.

`<version>/rctad_events.json` sits beside the devkit's 13 tables (the devkit reads only its own, so
it loads the set unmodified): one row per key frame with its sample token, the event in progress
(EVENTS: free, turn, follow, stop-for-lead, yield, obstacle, pass, cut-in, pull-out), the instance
token and category of the agent that causes it ("" for none), the bumper-to-bumper distance to it
along the ego's path (m, None when not following anything), how many lidar points that agent has
in the frame (so a reader can check it was seen) and the ego's speed.
"""
from __future__ import annotations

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
