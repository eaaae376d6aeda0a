"""Calibrate the per-class BEV-segmentation thresholds of a model on its TRAINING split (never on val).

    python benchmarks/calibrate_seg.py --checkpoint tiny-synth --out runs/seg-calibration [--card tiny-synth] \
        [--candidates 0.05,0.1,...,0.95]

(1) the model over its config's training split as `rctad eval` plays a split (scenes in order, temporal
state carried, batch 1, the card's other inference keys applied); (2) for every candidate threshold and
class, the IoU of `probability > t` accumulated over the split as Table IV accumulates it
(rctad/evaluation/seg_threshold.py: `ThresholdSweep`); (3) each class's threshold: the candidate with the
highest IoU (`choose_thresholds`; ties go to the one nearest 0.5). Writes OUT/seg_calibration.json and
prints the table. With --card NAME the thresholds join that shipped model's card `inference` keys
(`decode.seg_thresholds`, beside any there) with the calibration recorded; measure the card again
afterwards (`benchmarks/ship_model.py --remeasure`). The 320 training frames of the embedded default take
about 5 minutes on 2 cores.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from rctad.config import SEG_CLASSES
from rctad.runtime.model_io import load_model_for_eval
from rctad.evaluation.seg_threshold import DEFAULT_THRESHOLD, ThresholdSweep, choose_thresholds
from rctad.shipping import set_inference_keys
from rctad.utils.io import atomic_write_json
from rctad.zoo import resolve_checkpoint, shipped_dir

CANDIDATES = tuple(round(0.05 * i, 2) for i in range(1, 20))   # 0.05, 0.10, ..., 0.95


@torch.no_grad()
def sweep_training_split(checkpoint: Path, candidates: tuple[float, ...]) -> tuple[ThresholdSweep, str]:
    """The model's segmentation probabilities on its training split against the GT masks -> (sweep, split)."""
    from rctad.pipeline import build_eval_stream, ensure_dataroot, split_records

    model, cfg = load_model_for_eval(checkpoint, {}, torch.device("cpu"))
    cfg, root = ensure_dataroot(cfg)
    records = split_records(cfg, root, cfg.data.train_split)
    gt = {r.token: r.seg for r in records}
    sweep = ThresholdSweep(candidates)
    state = model.init_state(1)
    for batch in build_eval_stream(cfg, root, records, batch_size=1):
        out, state = model(batch, state)
        if not bool(batch["valid"][0]) or gt.get(batch["sample_token"][0]) is None:
            continue
        sweep.add(out["seg_logits"][0].sigmoid().float().numpy(), gt[batch["sample_token"][0]])
    return sweep, cfg.data.train_split


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True, help="a shipped model's name or a final.pt")
    ap.add_argument("--out", required=True)
    ap.add_argument("--candidates", default=",".join(f"{c:g}" for c in CANDIDATES))
    ap.add_argument("--card", default=None, help="write the thresholds into this shipped model's card")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    candidates = tuple(float(c) for c in args.candidates.split(","))
    sweep, split = sweep_training_split(resolve_checkpoint(args.checkpoint).path, candidates)
    chosen = choose_thresholds(sweep)
    iou = sweep.iou()                                                         # (T, C)
    miou = {f"{t:g}": float(np.nanmean(row)) for t, row in zip(candidates, iou)}
    best = [float(iou[candidates.index(t), c]) for c, t in enumerate(chosen)]
    record = {"split": split, "samples": sweep.num_samples, "candidates": list(candidates),
              "thresholds": dict(zip(SEG_CLASSES, chosen)),
              "mIoU_at_threshold": miou, "mIoU_chosen": float(np.mean(best)),
              "IoU": {f"{t:g}": dict(zip(SEG_CLASSES, map(float, row))) for t, row in zip(candidates, iou)}}
    atomic_write_json(out / "seg_calibration.json", record)
    print("thresh  mIoU   " + " ".join(f"{c[:8]:>8}" for c in SEG_CLASSES))
    for t, row in zip(candidates, iou):
        print(f"{t:6.2f}  {miou[f'{t:g}']:.4f} " + " ".join(f"{v:8.3f}" for v in row))
    print(f"chosen  {' '.join(f'{c}={t:g}' for c, t in zip(SEG_CLASSES, chosen))}: mIoU on {split} "
          f"{record['mIoU_chosen']:.4f} (all at {DEFAULT_THRESHOLD:g}: {miou.get(f'{DEFAULT_THRESHOLD:g}', float('nan')):.4f})")
    if args.card:
        path = shipped_dir() / f"{args.card}.json"
        set_inference_keys(path, {"decode.seg_thresholds": list(chosen)}, "seg_threshold_calibration", {
            **{k: record[k] for k in ("split", "samples", "candidates", "thresholds", "mIoU_at_threshold", "mIoU_chosen")},
            "command": "python benchmarks/calibrate_seg.py " + " ".join(argv if argv is not None else sys.argv[1:])})
        print(f"{path}: inference keys written; now run benchmarks/ship_model.py --remeasure")
    return 0


if __name__ == "__main__":
    sys.exit(main())
