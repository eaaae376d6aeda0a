"""Calibrate the class-wise circle-NMS radii of a model on its TRAINING split (never on val).

    python benchmarks/calibrate_nms.py --checkpoint tiny-synth --out /tmp/nms [--run RUN_DIR] \
        [--candidates 0.5,1,1.5,2,3,4,6,8] [--card tiny-synth]

(1) `rctad eval` of the checkpoint on its config's training split with no NMS (`--run`: an existing
such run directory instead); (2) its detection.json after circle NMS at each candidate radius, scored by
the devkit (rctad/evaluation/nms.py: `calibrate_radii`); (3) each class's radius: the candidate with the
highest AP of that class. Writes OUT/nms_calibration.json and prints the table. With --card NAME the
radii go into that shipped model's card as `inference` keys (what `rctad eval --checkpoint NAME` then
applies) with the calibration beside them; measure the card again afterwards
(`benchmarks/ship_model.py --remeasure`). A set passed with `--set decode.det_nms_radii=...` wins.
The 320 training frames of the embedded default take about 8 minutes of evaluation on 2 cores and
about 30 s of devkit scoring per candidate.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rctad.config import DETECTION_CLASSES
from rctad.evaluation.nms import calibrate_radii
from rctad.evaluation.request import EvalRequest
from rctad.evaluation.runner import evaluate
from rctad.shipping import set_inference_keys
from rctad.utils.io import atomic_write_json
from rctad.zoo import resolve_checkpoint, shipped_dir

NO_NMS = {"decode.det_nms_radii": ()}


def train_split_run(checkpoint: Path, out: Path) -> tuple[Path, str, str, str]:
    """Evaluate `checkpoint` on its training split without NMS -> (run dir, dataroot, version, split)."""
    from rctad.config import config_from_dict
    from rctad.pipeline import ensure_dataroot
    from rctad.runtime.checkpoint import load_checkpoint
    cfg, root = ensure_dataroot(config_from_dict(load_checkpoint(checkpoint)["config"]))
    run = out / "train_split_eval"
    evaluate(EvalRequest(checkpoint=checkpoint, out=run, split=cfg.data.train_split, overrides=NO_NMS,
                         device="cpu", overwrite=True, name="NMS calibration (training split, no NMS)"))
    return run, str(root), cfg.data.version, cfg.data.train_split


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True, help="a shipped model's name or a final.pt")
    ap.add_argument("--out", required=True)
    ap.add_argument("--run", default=None, help="an existing `rctad eval --split TRAIN --set decode.det_nms_radii=` run")
    ap.add_argument("--candidates", default="0.5,1,1.5,2,3,4,6,8")
    ap.add_argument("--card", default=None, help="write the radii into this shipped model's card")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    checkpoint = resolve_checkpoint(args.checkpoint).path
    if args.run:
        run = Path(args.run)
        cfg = json.loads((run / "metrics.json").read_text())["run"]
        root, version, split = cfg["dataroot"], cfg["version"], cfg["split"]
    else:
        run, root, version, split = train_split_run(checkpoint, out)
    submission = json.loads((run / "predictions" / "detection.json").read_text())
    candidates = [float(c) for c in args.candidates.split(",")]
    radii, results = calibrate_radii(submission, root, version, split, candidates)
    record = {"split": split, "version": version, "dataroot": root, "run": str(run), "candidates": candidates,
              "radii": dict(zip(DETECTION_CLASSES, radii)),
              "by_radius": {str(r): {"mAP": d["mAP"], "NDS": d["NDS"], "per_class_AP": d["per_class_AP"]}
                            for r, d in results.items()}}
    atomic_write_json(out / "nms_calibration.json", record)
    print("radius  mAP    NDS    " + " ".join(f"{c[:6]:>6}" for c in DETECTION_CLASSES))
    for r, d in results.items():
        print(f"{r:6.2f}  {d['mAP']:.4f} {d['NDS']:.4f} " + " ".join(f"{(d['per_class_AP'][c] or 0):6.3f}" for c in DETECTION_CLASSES))
    print("chosen  " + " ".join(f"{c}={r:g}" for c, r in zip(DETECTION_CLASSES, radii)))
    if args.card:
        path = shipped_dir() / f"{args.card}.json"
        set_inference_keys(path, {"decode.det_nms_radii": list(radii)}, "inference_calibration", {
            **{k: record[k] for k in ("split", "candidates", "radii")},
            "mAP_at_radius": {r: d["mAP"] for r, d in record["by_radius"].items()},
            "command": "python benchmarks/calibrate_nms.py " + " ".join(argv if argv is not None else sys.argv[1:])})
        print(f"{path}: inference keys written; now run benchmarks/ship_model.py --remeasure")
    return 0


if __name__ == "__main__":
    sys.exit(main())
