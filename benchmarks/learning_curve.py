"""What it takes to learn: train once, evaluate the weights every N steps on the val split.

    python benchmarks/learning_curve.py --out runs/curve --stage1 3000 --stage2 600 --every 500 \
        [--preset tiny] [--set key=value ...] [--dataroot D --version V] [--score-only]

One `rctad train` run (the same loop, schedule over the whole planned length; `train wall` counts from
the call, data set-up and the end-of-stage cue calibration included) keeps a weights-only
snapshot every `--every` steps (`train.snapshot_every`) and at the end of each stage. Each snapshot is
then settled on the training split exactly as the end of a stage does (BatchNorm statistics recomputed,
RCA cues calibrated: `rctad.train.settle.settle_statistics`)
and scored with `rctad eval` on the val split: detection mAP / NDS (devkit DetectionEval), BEV
segmentation mIoU and planning L2 (VAD protocol) beside the constant-velocity baseline. Prints one
markdown table and writes it, with every number, to <out>/curve.md and <out>/curve.json.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from rctad.config import build_config, parse_sets
from rctad.evaluation.request import EvalRequest
from rctad.evaluation.runner import evaluate
from rctad.model import build_model
from rctad.pipeline import ensure_dataroot
from rctad.runtime.checkpoint import atomic_save, load_checkpoint
from rctad.train.loop import snapshot_path, train
from rctad.train.settle import settle_statistics
from rctad.utils.io import atomic_write_text


def settled_copy(snapshot: Path, cfg, dataroot) -> Path:
    """The snapshot with its BatchNorm statistics and RCA cues settled (what the end of a stage does)."""
    ckpt = load_checkpoint(snapshot)
    model = build_model(cfg)
    model.load_state_dict(ckpt["model"])
    model.to("cuda" if torch.cuda.is_available() else "cpu")
    settle_statistics(model, cfg, dataroot)
    ckpt["model"] = {k: v.cpu() for k, v in model.state_dict().items()}
    return atomic_save(ckpt, snapshot.with_name(snapshot.stem + "_cal.pt"))


def score(snapshot: Path, cfg, dataroot, out: Path, eval_root: str | None) -> dict:
    ckpt = settled_copy(snapshot, cfg, dataroot)
    metrics = evaluate(EvalRequest(checkpoint=ckpt, out=out, dataroot=eval_root, overwrite=True))   # its own folder
    seg, det, plan = metrics["segmentation"], metrics["detection"], metrics["planning"]
    return {"mAP": det["mAP"], "NDS": det["NDS"], "mIoU": seg["mIoU"], "IoU": seg["IoU"],
            "L2": plan["L2"]["avg"], "L2_cv": plan["baseline_cv"]["L2"]["avg"]}


def table(rows: list[dict]) -> str:
    lines = ["| stage | step | train wall (s) | mAP | NDS | mIoU | drivable / divider / vehicle IoU | L2 (m) | CV L2 (m) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        iou = r["IoU"]
        lines.append(f"| {r['stage']} | {r['step']} | {r['wall_s']:.0f} | {r['mAP']:.3f} | {r['NDS']:.3f} | "
                     f"{r['mIoU']:.3f} | {iou['drivable_area']:.2f} / {iou['divider']:.2f} / {iou['vehicle']:.2f} | "
                     f"{r['L2']:.3f} | {r['L2_cv']:.3f} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/curve")
    ap.add_argument("--preset", default="tiny")
    ap.add_argument("--stage1", type=int, default=3000)
    ap.add_argument("--stage2", type=int, default=600)
    ap.add_argument("--every", type=int, default=500)
    ap.add_argument("--set", action="append", default=[], dest="sets")
    ap.add_argument("--dataroot", default="")
    ap.add_argument("--version", default="")
    ap.add_argument("--score-only", action="store_true", help="re-score the snapshots of an existing --out")
    args = ap.parse_args()
    out = Path(args.out)
    sets = {"train.stage1_steps": args.stage1, "train.stage2_steps": args.stage2,
            "train.snapshot_every": args.every, "train.time_budget_s": 0.0, **parse_sets(args.sets)}
    if args.dataroot:
        sets["data.dataroot"] = args.dataroot
    if args.version:
        sets["data.version"] = args.version
    cfg = build_config(args.preset, overrides=sets)
    started = time.time()                    # metrics.jsonl stamps its lines with time.time()
    if args.score_only:
        started = json.loads((out / "metrics.jsonl").read_text().splitlines()[0])["time"]
    else:
        train(cfg, out, overwrite=True, show_progress=False)
    train_wall = time.time() - started
    cfg, dataroot = ensure_dataroot(cfg)
    torch.set_grad_enabled(True)
    log = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines() if line.strip()]
    if args.score_only:
        train_wall = log[-1]["time"] - started
    rows = []
    for stage, steps in ((1, args.stage1), (2, args.stage2)):
        marks = sorted(set(range(args.every, steps + 1, args.every)) | ({steps} if steps else set()))
        for step in marks:
            snap = snapshot_path(out, stage, step)
            if not snap.exists():  # the stage end is not a multiple of --every: final/stage1 weights
                snap = out / ("stage1.pt" if stage == 1 and args.stage2 else "final.pt")
            at = [r["time"] for r in log if r["stage"] == stage and r["step"] <= step]
            row = {"stage": stage, "step": step, "wall_s": (max(at) - started) if at else float("nan")}
            row.update(score(snap, cfg, dataroot, out / "eval" / f"stage{stage}_step{step:06d}", args.dataroot or None))
            rows.append(row)
            print(table(rows[-1:]).splitlines()[-1], flush=True)
    text = (f"Learning curve of preset {args.preset} ({' '.join(args.sets) or 'defaults'}); "
            f"training wall {train_wall:.0f} s\n\n" + table(rows) + "\n")
    atomic_write_text(out / "curve.md", text)
    atomic_write_text(out / "curve.json", json.dumps(rows, indent=1))
    print(text)


if __name__ == "__main__":
    main()
