"""Wall time of `rctad drive` with a checkpoint: one 20 s episode (a car parked in the next lane, so
nothing ends it early), split into drawing the six cameras and planning, per key frame.

    python benchmarks/closed_loop.py [--checkpoint tiny-synth-2] [--duration 20]

Prints one JSON object: seconds per key frame for the cameras (draw + crop) and the planner, the
episode's wall time, the CPU and the torch threads (1, as `rctad drive` sets).
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--checkpoint", default="tiny-synth-2")
    ap.add_argument("--duration", type=float, default=20.0)
    args = ap.parse_args()
    import torch
    from rctad.closedloop import loop
    from rctad.closedloop.episode import build_episode
    from rctad.closedloop.model_planner import CheckpointPlanner
    from rctad.closedloop.run import cpu_name
    from rctad.closedloop.scenarios import load_scenarios
    from rctad.zoo import resolve_checkpoint

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.json"
        path.write_text(json.dumps({"scenarios": [{"name": "bench", "type": "stationary", "location": "boston-seaport",
                                                   "duration": args.duration, "actor": {"lateral": -3.5},
                                                   "seeds": 1}]}))
        ep = build_episode(load_scenarios(str(path))[0], 0)
    planner = CheckpointPlanner(resolve_checkpoint(args.checkpoint).path)
    spent = {"cameras": 0.0, "planner": 0.0}
    frame, plan = loop.Cameras.frame, planner.plan

    def timed(key, fn):
        def run(*a, **k):
            t = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[key] += time.perf_counter() - t
        return run
    loop.Cameras.frame = timed("cameras", frame)
    planner.plan = timed("planner", plan)
    t0 = time.perf_counter()
    trace = loop.drive_episode(ep, planner)
    wall = time.perf_counter() - t0
    n = len(trace.plans)
    print(json.dumps({"checkpoint": args.checkpoint, "episode_s": args.duration, "keyframes": n,
                      "collision": trace.collision is not None, "wall_s": round(wall, 2),
                      "cameras_s_per_keyframe": round(spent["cameras"] / n, 3),
                      "planner_s_per_keyframe": round(spent["planner"] / n, 3),
                      "render_hw": list(planner.hw), "network_hw": list(planner.net_hw),
                      "cpu": cpu_name(), "torch_threads": torch.get_num_threads()}, indent=1))


if __name__ == "__main__":
    main()
