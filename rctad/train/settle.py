"""What the end of a training stage measures on the training split with the final weights:

1. BatchNorm statistics of the split, not of its last scene (rctad/train/precise_bn.py; `train.precise_bn`,
   not in the paper: off keeps the moving averages);
2. RCA's calibration under those statistics (rctad/train/calibrate.py): the cue reference and floor, and
   the Eq. 2 weights (`train.fit_alphas`), which `with_fitted_alphas` records in the run's config.

The passes scale with the run: a stage of S optimiser steps plays min(configured, max(MIN_PASS_FRAMES, S))
frames per pass (`train.bn_frames`, `train.calibration_frames`), so that a 3-step smoke run does not
spend minutes measuring; `pass_lines` says what they cost before the first step.
"""
from __future__ import annotations

from rctad.config import Config
from rctad.train.calibrate import CALIBRATION_FAULTS, calibrate_reliability
from rctad.train.precise_bn import recompute_batchnorm_stats

MIN_PASS_FRAMES = 16


def pass_frames(configured: int, steps: int | None) -> int:
    """Frames one end-of-stage pass plays after a stage of `steps` steps (None: as configured)."""
    return configured if steps is None else min(configured, max(MIN_PASS_FRAMES, steps))


def pass_lines(cfg: Config, planned: dict[int, int]) -> list[str]:
    """The plan's lines about a `--max-steps` cap and the end-of-stage passes (frames played after each stage)."""
    parts, lines = [], []
    for stage, steps in planned.items():
        configured = cfg.train.stage1_steps if stage == 1 else cfg.train.stage2_steps
        if steps < configured:
            lines.append(f"plan: --max-steps caps stage {stage} at {steps} of its {configured} steps")
        bn = pass_frames(cfg.train.bn_frames, steps) if cfg.train.precise_bn else 0
        cal = pass_frames(cfg.train.calibration_frames, steps) * (1 + len(CALIBRATION_FAULTS))
        parts.append(f"stage {stage}: {bn} BatchNorm + {cal} RCA calibration frames")
    return lines + ["plan: after each stage, evaluation passes over training frames (" + "; ".join(parts) + ")"]


def settle_statistics(model, cfg: Config, dataroot, *, steps: int | None = None, rank: int = 0,
                      world: int = 1) -> dict | None:
    """BatchNorm statistics, then RCA's calibration; returns the calibration (None without RCA)."""
    if cfg.train.precise_bn:
        recompute_batchnorm_stats(model, cfg, dataroot, rank=rank, world=world,
                                  frames=pass_frames(cfg.train.bn_frames, steps))
    return calibrate_reliability(model, cfg, dataroot, rank=rank, world=world,
                                 frames=pass_frames(cfg.train.calibration_frames, steps))


def with_fitted_alphas(cfg: Config, calibration: dict | None) -> Config:
    """The run's config with the fitted Eq. 2 weights as `rca.alphas` (unchanged when none were fitted)."""
    fit = (calibration or {}).get("alphas")
    if not fit or not fit.get("fitted"):
        return cfg
    return cfg.with_overrides({"rca.alphas": tuple(fit["alphas"])})
