"""Is BEV segmentation limited by the Eq. 14 head or by the BEV it reads? The head trained alone on frozen BEV.

    python benchmarks/seg_probe.py --checkpoint runs/x/stage1.pt --epochs 8 [--cache /tmp/bev.pt] \
        [--from-checkpoint | --head-convs 3] [--lr 1e-3] [--batch 4] [--set loss.seg_pos_weight=...]

The checkpoint's model (backbone, BEV encoder, RCA) runs once over the training and the val split in scene
order, in eval mode, and the BEV that the Detection and Segmentation Head reads is kept for every valid
frame with its GT masks (`--cache` keeps them on disk for the next probe of the same checkpoint file). A
new Eq. 14 head (the checkpoint's own with --from-checkpoint; with --head-convs K > 1, K - 1 more
Conv3x3-BN-ReLU blocks in front of it, a wider receptive field than the paper's head) is then trained on the training BEVs alone,
frames shuffled, AdamW on the stage-1 segmentation loss (rctad.model.perception_loss.segmentation_loss).
After every epoch it is scored on val with the Table IV protocol (sigmoid > 0.5, IoU accumulated over the
split), the whole grid and per range band.

Joint training spends about one step per second on the whole model at 2 cores; this trains the head alone
in 15-25 s per epoch of 320 frames at 100 x 100 (2 cores), so a head that has not had the steps is told
apart from a BEV that does not hold the classes (the probe's mIoU is what the head can read from this
BEV, not a trained model's score).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from rctad.config import SEG_CLASSES, parse_sets
from rctad.runtime.model_io import load_model_for_eval
from rctad.evaluation.segmentation import SegmentationAccumulator
from rctad.model.det_head import segmentation_head
from rctad.model.params import grid_of
from rctad.model.perception_loss import segmentation_loss
from rctad.pipeline import build_eval_stream, ensure_dataroot, split_records
from rctad.runtime.checkpoint import atomic_save


def head_inputs(model, cfg, dataroot, split: str) -> dict:
    """Every valid frame of `split` in scene order -> {"bev": (N, C, Hb, Wb) fp16, "seg": (N, 6, Hb, Wb) bool}."""
    seen: dict = {}
    forward = model.det_seg.forward

    def keep(bev, *args, **kwargs):
        seen["bev"] = bev
        return forward(bev, *args, **kwargs)

    model.det_seg.forward = keep
    bevs, segs, state = [], [], model.init_state(1)
    try:
        with torch.no_grad():
            for batch in build_eval_stream(cfg, dataroot, split_records(cfg, dataroot, split)):
                _, state = model(batch, state)
                if bool(batch["valid"][0]):
                    bevs.append(seen["bev"][0].half())
                    segs.append(batch["seg"][0] > 0.5)
    finally:
        del model.det_seg.forward   # back to the class's method
    return {"bev": torch.stack(bevs), "seg": torch.stack(segs)}


def cached_inputs(args, model, cfg, dataroot) -> dict:
    """{"train": ..., "val": ...} from --cache when it was written for this checkpoint file, else computed."""
    stat = Path(args.checkpoint).stat()
    key = f"{Path(args.checkpoint).resolve()} {stat.st_size} {stat.st_mtime_ns}"
    if args.cache and Path(args.cache).exists():
        data = torch.load(args.cache, weights_only=True)
        if data.get("checkpoint") == key:
            return data
    data = {"checkpoint": key, "train": head_inputs(model, cfg, dataroot, cfg.data.train_split),
            "val": head_inputs(model, cfg, dataroot, cfg.data.val_split)}
    if args.cache:
        atomic_save(data, Path(args.cache))
    return data


def train_epoch(head, opt, data: dict, cfg, batch: int, gen: torch.Generator) -> float:
    head.train()
    order, losses = torch.randperm(len(data["bev"]), generator=gen), []
    for i in range(0, len(order), batch):
        idx = order[i:i + batch]
        logits = head(data["bev"][idx].float())                                  # (b, 6, Hb, Wb)
        valid = torch.ones(len(idx), dtype=torch.bool)
        loss = cfg.loss.seg * segmentation_loss(logits, data["seg"][idx], valid, cfg.loss.seg_pos_weight)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(head.parameters(), cfg.train.grad_clip)
        opt.step()
        losses.append(float(loss.detach()))
    return sum(losses) / len(losses)


@torch.no_grad()
def score(head, data: dict, grid) -> dict:
    head.eval()
    acc = SegmentationAccumulator(grid=grid)
    for i in range(0, len(data["bev"]), 8):
        pred = head(data["bev"][i:i + 8].float()).sigmoid() > 0.5
        acc.add(pred.numpy(), data["seg"][i:i + 8].numpy())
    return acc.result().to_dict()


def line(res: dict) -> str:
    """'mIoU m (class IoUs) | band mIoU ...' in fractions."""
    def f(v, digits=3):
        return "-" if v is None else f"{v:.{digits}f}"
    ious = " ".join(f(res["IoU"][c], 2) for c in SEG_CLASSES)
    bands = " ".join(f"{name} {f(b['mIoU'])}" for name, b in res.get("by_range", {}).get("bands", {}).items())
    return f"mIoU {f(res['mIoU'])} ({ious}) | {bands}"


def probe_head(dim: int, convs: int) -> torch.nn.Sequential:
    """Eq. 14 (convs = 1), or convs - 1 Conv3x3-BN-ReLU blocks in front of it."""
    extra = [m for _ in range(convs - 1) for m in (torch.nn.Conv2d(dim, dim, 3, padding=1, bias=False),
                                                  torch.nn.BatchNorm2d(dim), torch.nn.ReLU(inplace=True))]
    return torch.nn.Sequential(*extra, *segmentation_head(dim))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True, help="an rctad checkpoint (stage1.pt, final.pt)")
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--cache", default="", help="file that keeps the extracted BEVs between probes")
    ap.add_argument("--from-checkpoint", action="store_true", help="start from the checkpoint's Eq. 14 head")
    ap.add_argument("--head-convs", type=int, default=1, help="3x3 conv blocks of the probed head (1: Eq. 14)")
    ap.add_argument("--set", action="append", default=[], dest="sets", help="loss.* key=value")
    args = ap.parse_args()
    if args.head_convs < 1 or (args.from_checkpoint and args.head_convs != 1):
        ap.error("--head-convs must be >= 1, and 1 with --from-checkpoint (the checkpoint's head is Eq. 14)")
    for kv in args.sets:   # the BEVs are extracted once, before the overrides apply
        if "=" not in kv or not kv.split("=", 1)[0].startswith("loss."):
            ap.error(f"--set {kv}: only loss.* keys change the probe (key=value)")
    model, cfg = load_model_for_eval(Path(args.checkpoint), {}, torch.device("cpu"))
    if model.det_seg is None:
        ap.error(f"{args.checkpoint}: this model has no Detection and Segmentation Head (model.det_seg_head=false)")
    cfg, dataroot = ensure_dataroot(cfg)
    data = cached_inputs(args, model, cfg, dataroot)
    cfg = cfg.with_overrides(parse_sets(args.sets))
    grid = grid_of(cfg)
    torch.manual_seed(cfg.train.seed)
    head = probe_head(cfg.model.embed, args.head_convs)
    if args.from_checkpoint:
        head.load_state_dict(model.det_seg.seg_head.state_dict())
    opt = torch.optim.AdamW(head.parameters(), lr=args.lr, weight_decay=cfg.train.weight_decay)
    gen = torch.Generator().manual_seed(cfg.train.seed)
    print(f"{len(data['train']['bev'])} training / {len(data['val']['bev'])} val frames; IoU order {', '.join(SEG_CLASSES)}")
    print("checkpoint's own head, val:", line(score(model.det_seg.seg_head, data["val"], grid)), flush=True)
    for epoch in range(1, args.epochs + 1):
        started = time.time()
        loss = train_epoch(head, opt, data["train"], cfg, args.batch, gen)
        print(f"epoch {epoch} ({time.time() - started:.0f} s) train loss {loss:.4f} | val {line(score(head, data['val'], grid))}",
              flush=True)
    print("train (last epoch's head):", line(score(head, data["train"], grid)))


if __name__ == "__main__":
    main()
