"""Issue 34's three ego-status settings on val: planning on all and hard frames, and with every camera black.

    python benchmarks/ego_status_on_val.py [--checkpoint tiny-synth-2] [--epochs 6] \
        [--settings history,velocity,none,history+agent_set] [--set planner.KEY=VALUE] [--out ego_status_val.json]

The checkpoint's perception, frozen, runs once over the training split, over val and over val with every
camera black (the planning probe's camera_crash on all frames and cameras, rctad/evaluation/planning_probe.py),
and the planner's inputs are kept (benchmarks/planner_probe.py). For each setting of
benchmarks/choose_ego_status.py a new planner is trained `--epochs` epochs on all training frames in scene
order (the stage-2 ego loss, AdamW: the choice's recipe on the whole split) and run over val twice, with
the clean and the blind inputs. Printed per setting, over val frames with a full 3 s future: the chosen
mode's L2 at 1 / 2 / 3 s averaged (the choice's score) on all and on the hard frames, the hard frames' L2
at 3 s clean and blind (issue 34's "it looks": >= +50 %), and how far the blind plans move (mean per-waypoint
distance, mean and max over frames); constant velocity's beside them. A setting named `NAME+agent_set`
is NAME with `planner.agent_set=true` (rctad/model/planner/agent_set.py). This scores the settings, it does
not choose (the choice is made on training folds); the planners here are not the shipped one, which was
trained by `rctad train` (docs/shipped-model.md).
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from choose_ego_status import SETTINGS, chosen_plans, l2_avg
from planner_probe import planner_inputs, play
from rctad.config import parse_sets
from rctad.evaluation.planning_probe import blind_schedule
from rctad.evaluation.subsets import hard_frames
from rctad.model.params import planner_params
from rctad.model.planner.planner import TemporalTrajectoryPlanner
from rctad.pipeline import ensure_dataroot, split_records
from rctad.runtime.model_io import load_model_for_eval
from rctad.utils.io import atomic_write_json
from rctad.zoo import resolve_checkpoint


def summary(clean: dict, blind: dict, hard: set) -> dict:
    """The printed numbers of one setting from its `chosen_plans` over clean and blind val (module doc)."""
    mean = lambda xs: sum(xs) / len(xs) if xs else float("nan")  # noqa: E731
    on_hard = [t for t in clean if t in hard]
    moved = [float((clean[t][0] - blind[t][0]).norm(dim=-1).mean()) for t in clean]
    h3 = mean([float((clean[t][0][-1] - clean[t][1][-1]).norm()) for t in on_hard])
    b3 = mean([float((blind[t][0][-1] - blind[t][1][-1]).norm()) for t in on_hard])
    return {"all_L2_avg": mean([l2_avg(p, g) for p, g, _ in clean.values()]),
            "hard_L2_avg": mean([l2_avg(*clean[t][:2]) for t in on_hard]),
            "cv_all_L2_avg": mean([l2_avg(c, g) for _, g, c in clean.values()]),
            "cv_hard_L2_avg": mean([l2_avg(clean[t][2], clean[t][1]) for t in on_hard]),
            "hard_L2_3s": h3, "blind_hard_L2_3s": b3, "blind_change": (b3 - h3) / h3 if h3 else None,
            "blind_moved_mean_m": mean(moved), "blind_moved_max_m": max(moved) if moved else None,
            "frames": len(clean), "hard_frames": len(on_hard)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default="tiny-synth-2", help="a final.pt or a shipped model's name")
    ap.add_argument("--epochs", type=int, default=6)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--settings", default=",".join(SETTINGS))
    ap.add_argument("--set", action="append", default=[], dest="sets", help="planner.* key=value for every setting")
    ap.add_argument("--out", default="ego_status_val.json")
    args = ap.parse_args()
    names = [n for n in args.settings.split(",") if n]
    unknown = [n for n in names if n.partition("+")[0] not in SETTINGS or n.partition("+")[2] not in ("", "agent_set")]
    if unknown or any(not k.startswith("planner.") for k in parse_sets(args.sets)):
        ap.error(f"--settings from {', '.join(SETTINGS)} (each may end in +agent_set); --set planner.* keys only")
    model, cfg = load_model_for_eval(resolve_checkpoint(args.checkpoint).path, {}, torch.device("cpu"))
    cfg, dataroot = ensure_dataroot(cfg)
    hard = hard_frames(split_records(cfg, dataroot, cfg.data.val_split))
    train = planner_inputs(model, cfg, dataroot, cfg.data.train_split)
    val = planner_inputs(model, cfg, dataroot, cfg.data.val_split)
    val_blind = planner_inputs(model, cfg, dataroot, cfg.data.val_split, corruption=blind_schedule(0))
    result = {"checkpoint": args.checkpoint, "epochs": args.epochs, "sets": args.sets, "settings": {}}
    for name in names:
        base, _, extra = name.partition("+")
        pcfg = cfg.with_overrides({**SETTINGS[base], **({"planner.agent_set": True} if extra else {}),
                                   **parse_sets(args.sets)})
        t0 = time.time()
        torch.manual_seed(cfg.train.seed)
        planner = TemporalTrajectoryPlanner(planner_params(pcfg))
        opt = torch.optim.AdamW(planner.parameters(), lr=args.lr, weight_decay=pcfg.train.weight_decay)
        for _ in range(args.epochs):
            play(planner, train, pcfg, opt)
        result["settings"][name] = {**summary(chosen_plans(planner, val), chosen_plans(planner, val_blind), hard),
                                    "wall_s": round(time.time() - t0, 1)}
        print(name, json.dumps(result["settings"][name]), flush=True)
    atomic_write_json(Path(args.out), result)


if __name__ == "__main__":
    main()
