"""A copy of a checkpoint with config switches applied and RCA's cues re-calibrated under them.

A switch that changes what a cue measures (`rca.conf_cue`) makes the stored calibration reference
(measured under the old rule) meaningless; this script re-runs the end-of-stage calibration
(rctad/train/calibrate.py) on the training split with the switched config and writes a new checkpoint
whose config records the switch. Used for docs/rca-switches.md:

    python benchmarks/recalibrated_checkpoint.py tiny-synth-2 /tmp/tiny-synth-2-conf-mean.pt rca.conf_cue=mean
"""
from __future__ import annotations

import sys

import torch

from rctad.config import config_from_dict, parse_sets
from rctad.model import build_model
from rctad.pipeline import ensure_dataroot
from rctad.runtime.checkpoint import atomic_save, load_checkpoint
from rctad.train.calibrate import calibrate_reliability
from rctad.train.settle import with_fitted_alphas
from rctad.zoo import resolve_checkpoint


def main(spec: str, out: str, *sets: str) -> None:
    ckpt = load_checkpoint(resolve_checkpoint(spec).path)
    cfg = config_from_dict(ckpt["config"]).with_overrides(parse_sets(sets))
    model = build_model(cfg)
    model.load_state_dict(ckpt["model"])
    torch.manual_seed(cfg.train.seed)
    data_cfg, dataroot = ensure_dataroot(cfg)
    calibration = calibrate_reliability(model, data_cfg, dataroot)
    atomic_save({**ckpt, "config": with_fitted_alphas(cfg, calibration).to_dict(), "model": model.state_dict()}, out)
    print(f"wrote {out}; cue calibration: {calibration}")


if __name__ == "__main__":
    main(*sys.argv[1:])
