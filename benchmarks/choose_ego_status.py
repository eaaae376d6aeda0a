"""Which `planner.ego_status` ships (issue 34): chosen on the training split's hard frames, never on val.

    python benchmarks/choose_ego_status.py --checkpoint RUN/final.pt [--epochs 8] [--out choice.json]

The checkpoint's perception (a stage-1 run: encoder, heads, tracker) runs once over the training split in
eval mode and the planner's inputs of every frame are kept (benchmarks/planner_probe.py). The training
scenes are split in two folds (alternate scenes); for each setting, history (`planner.cv_prior=true`),
velocity (`cv_prior=true`) and none (the paper's Eq. 9-10 inputs, `cv_prior=false`), a new planner is
trained on one fold's frames in scene order for `--epochs` epochs (the stage-2 ego loss, AdamW) and
scored on the other fold's hard frames (rctad.evaluation.subsets: neither constant velocity nor constant
acceleration within 3 m at 3 s), then the folds swap. The score is the chosen mode's L2 at 1 / 2 / 3 s
averaged (VAD's L2 avg, per frame) over both folds' hard frames; the lowest ships. Printed with it: the
same on all frames, and constant velocity's.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from planner_probe import planner_inputs, play
from rctad.runtime.model_io import load_model_for_eval
from rctad.evaluation.subsets import hard_frames
from rctad.model.planner.planner import PlannerSlot, TemporalTrajectoryPlanner, constant_velocity_prior
from rctad.pipeline import ensure_dataroot, split_records
from rctad.model.params import planner_params
from rctad.utils.io import atomic_write_json

SETTINGS = {"history": {"planner.ego_status": "history", "planner.cv_prior": True},
            "velocity": {"planner.ego_status": "velocity", "planner.cv_prior": True},
            "none": {"planner.ego_status": "none", "planner.cv_prior": False}}
SECONDS = (1, 3, 5)   # future steps 2, 4, 6 at 2 Hz: 1 s, 2 s, 3 s (indices into the 6-step plan)


def chosen_plans(planner, frames: list[dict]) -> dict:
    """token -> (chosen-mode plan (T, 2), GT (T, 2), constant velocity (T, 2)) for the frames with a full
    future, the planner run over `frames` in scene order (its Eq. 9 state reset at scene starts)."""
    planner.eval()
    slot, out = PlannerSlot(), {}
    with torch.no_grad():
        for f in frames:
            if f["is_first"]:
                slot.reset()
            o = planner(f["bev"], f["ego_history"], f["ego_mask"], [slot], f["agents"], f["map_out"])
            if f["valid"] and f["future_mask"].all():
                cmd, gt = f["command"], f["future"]
                cv = constant_velocity_prior(f["ego_history"], f["ego_mask"], gt.shape[0])[0]
                out[f["token"]] = (o["plan_all"][0, cmd, int(o["plan_logits"][0, cmd].argmax())], gt, cv)
    return out


def l2_avg(plan: torch.Tensor, gt: torch.Tensor) -> float:
    """The choice's score of one frame: L2 at 1 / 2 / 3 s averaged."""
    return float(torch.stack([(plan[i] - gt[i]).norm() for i in SECONDS]).mean())


def l2_rows(planner, frames: list[dict], cfg) -> list[tuple[str, float, float]]:
    """(token, chosen-mode L2 avg at 1/2/3 s, constant velocity's) per frame with a full future, in scene order."""
    return [(t, l2_avg(p, gt), l2_avg(cv, gt)) for t, (p, gt, cv) in chosen_plans(planner, frames).items()]


def folds(frames: list[dict]) -> tuple[list[dict], list[dict]]:
    """Alternate scenes into two folds, each in scene order."""
    scenes = list(dict.fromkeys(f["scene"] for f in frames))
    a = {s for i, s in enumerate(scenes) if i % 2 == 0}
    return [f for f in frames if f["scene"] in a], [f for f in frames if f["scene"] not in a]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--out", default="ego_status_choice.json")
    args = ap.parse_args()
    model, cfg = load_model_for_eval(Path(args.checkpoint), {}, torch.device("cpu"))
    cfg, dataroot = ensure_dataroot(cfg)
    records = split_records(cfg, dataroot, cfg.data.train_split)
    hard = hard_frames(records)
    frames = planner_inputs(model, cfg, dataroot, cfg.data.train_split)
    fold_a, fold_b = folds(frames)
    print(f"{len(frames)} training frames, {len(hard)} hard; folds of {len(fold_a)} / {len(fold_b)} frames", flush=True)
    result = {"checkpoint": args.checkpoint, "epochs": args.epochs, "hard_frames": len(hard), "settings": {}}
    for name, sets in SETTINGS.items():
        pcfg = cfg.with_overrides(sets)
        rows, t0 = [], time.time()
        for fit, held in ((fold_a, fold_b), (fold_b, fold_a)):
            torch.manual_seed(cfg.train.seed)
            planner = TemporalTrajectoryPlanner(planner_params(pcfg))
            opt = torch.optim.AdamW(planner.parameters(), lr=args.lr, weight_decay=pcfg.train.weight_decay)
            for _ in range(args.epochs):
                play(planner, fit, pcfg, opt)
            rows += l2_rows(planner, held, pcfg)
        on_hard = [r for r in rows if r[0] in hard]
        mean = lambda sel, i: sum(r[i] for r in sel) / len(sel) if sel else float("nan")  # noqa: E731
        result["settings"][name] = {"hard_L2_avg": mean(on_hard, 1), "all_L2_avg": mean(rows, 1),
                                    "hard_cv_L2_avg": mean(on_hard, 2), "all_cv_L2_avg": mean(rows, 2),
                                    "hard_frames_scored": len(on_hard), "frames_scored": len(rows),
                                    "wall_s": round(time.time() - t0, 1)}
        print(name, json.dumps(result["settings"][name]), flush=True)
    if not hard:
        raise SystemExit("the training split has no hard frames: nothing to choose on (a larger set, `rctad synth --scenes`)")
    result["chosen"] = min(result["settings"], key=lambda n: result["settings"][n]["hard_L2_avg"])
    atomic_write_json(Path(args.out), result)
    print(f"chosen: planner.ego_status={result['chosen']} (lowest hard-frame L2 avg over both folds) -> {args.out}")


if __name__ == "__main__":
    main()
