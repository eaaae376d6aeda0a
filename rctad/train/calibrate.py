"""Calibration of RCA after a training stage, on training frames only (never val):

1. the two points of each cue (`cues.calibrate_cues`):
   - the reference: the `train.cue_reference_quantile` quantile (default 0.05) of each Eq. 2 cue's goodness
     (the cue; 1 - H for the entropy) over clean training frames, so that 95 % of them score 1 on each cue;
   - the floor: the worst, over the calibration faults, of the cue's median goodness under that fault;
2. the Eq. 2 weights (`train.fit_alphas`, rctad/train/alpha_fit.py): the paper calibrates alpha_1..5 on the
   validation set; we fit them on the same training frames, clean against the calibration faults.

The calibration faults are `CALIBRATION_FAULTS`, Gaussian noise and rectangular occlusions on every
camera, each at a mild and a strong severity: families that `rctad demo`'s grid (camera crash, frame loss, motion blur, low light) does not
contain, so that the grid measures RCA on faults it was not calibrated on. (Before, the floor was the
median with every camera black, which is the grid's camera_crash.)

Each pass plays `frames` training key frames spread over the split in eval mode (rctad/train/frame_pass.py;
a fault's randomness comes from its own seeded schedule). Under DDP every rank plays its own scenes; the
cue rows are gathered on rank 0, which computes the calibration and shares it, so every rank holds the
same buffers and weights. Reference and floor are buffers saved with the weights; the weights are
written into the run's `rca.alphas` (rctad/train/loop.py), so that an explicit `--set rca.alphas=...`
or `rctad ablate --alphas` still wins at evaluation.
"""
from __future__ import annotations

import math

import torch

from rctad.model.rca.module import CUE_KEYS
from rctad.train.alpha_fit import fit_alphas

# (type, severity): a mild and a strong severity of noise and of occlusion, so that the weights must also
# route mild degradation (with the strong ones alone, a cue that only strong noise moves can win the fit)
CALIBRATION_FAULTS = (("gaussian_noise", "1"), ("gaussian_noise", "3"), ("patch", "2"), ("patch", "4"))


@torch.no_grad()
def calibrate_reliability(model, cfg, dataroot, *, rank: int = 0, world: int = 1, frames: int = 48) -> dict | None:
    """Measure and set the cue reference and floor, fit the Eq. 2 weights (`train.fit_alphas`); returns
    {"reference", "floor", "faults", "alphas": AlphaFit dict or None} (None when the model has no RCA).
    The fitted weights are set on the model (`RCA.use_alphas`); the caller records them in the config."""
    from rctad.corruptions.schedule import Schedule
    from rctad.runtime.distributed import DistInfo, gather_to_main, share_from_main

    rca = getattr(model, "rca", None)
    if rca is None:
        return None
    was_training = model.training
    rca.cue_reference.fill_(float("nan"))                      # measure the raw cues
    rca.cue_floor.fill_(float("nan"))
    model.eval()
    passes = {"clean": _cue_rows(model, cfg, dataroot, None, rank, world, frames)}
    for name, severity in CALIBRATION_FAULTS:
        passes[f"{name}:{severity}"] = _cue_rows(model, cfg, dataroot, Schedule.parse(type=name, severity=severity), rank, world, frames)
    model.train(was_training)
    info = DistInfo(rank=rank, world=world, device=rca.cue_reference.device)
    parts = gather_to_main(passes, info)
    result = _calibration(_pooled(parts), cfg) if parts is not None else None
    result = share_from_main(result, info)
    rca.cue_reference.copy_(torch.tensor([result["reference"][k] for k in CUE_KEYS], dtype=rca.cue_reference.dtype))
    rca.cue_floor.copy_(torch.tensor([result["floor"][k] for k in CUE_KEYS], dtype=rca.cue_floor.dtype))
    if result["alphas"] is not None and result["alphas"]["fitted"]:
        rca.use_alphas(tuple(result["alphas"]["alphas"]))
    return result


def _pooled(parts: list[dict]) -> dict[str, list[dict]]:
    return {name: [row for part in parts for row in part[name]] for name in parts[0]}


def _calibration(passes: dict[str, list[dict]], cfg) -> dict:
    """Reference, floor and weights from the raw cue rows of every pass (pure; rank 0 under DDP)."""
    from rctad.model.rca.cues import calibrate_cues

    clean, faults = passes["clean"], {k: v for k, v in passes.items() if k != "clean"}
    q = cfg.train.cue_reference_quantile
    reference = {k: goodness_quantile(_column(clean, k), k, q) for k in CUE_KEYS}
    floor = {k: worst_goodness([goodness_quantile(_column(rows, k), k, 0.5) for rows in faults.values()], k)
             for k in CUE_KEYS}
    fit = None
    if cfg.train.fit_alphas:
        ref, low = [reference[k] for k in CUE_KEYS], [floor[k] for k in CUE_KEYS]
        calibrated = lambda rows: [calibrate_cues(r, ref, CUE_KEYS, low) for r in rows]  # noqa: E731
        if not cfg.rca.calibrate_cues:
            calibrated = lambda rows: rows  # noqa: E731   (the model scores the cues as computed)
        bad = [row for rows in faults.values() for row in calibrated(rows)]
        fit = fit_alphas(calibrated(clean), bad, cfg.rca.tau, tuple(cfg.rca.alphas)).to_dict()
    return {"reference": reference, "floor": floor, "faults": [f"{n}:{s}" for n, s in CALIBRATION_FAULTS],
            "frames": {name: len(rows) for name, rows in passes.items()}, "alphas": fit}


def _column(rows: list[dict], key: str) -> list[float]:
    return [float(r[key]) for r in rows if r.get(key) is not None and math.isfinite(float(r[key]))]


def goodness_quantile(values: list[float], key: str, q: float) -> float:
    """The raw cue value at goodness quantile q: the q quantile of the cue, the 1 - q quantile of the
    entropy H (whose goodness is 1 - H); linear interpolation (torch.quantile). NaN for no values."""
    if not values:
        return float("nan")
    return float(torch.tensor(values, dtype=torch.float64).quantile(1.0 - q if key == "entropy" else q))


def worst_goodness(values: list[float], key: str) -> float:
    """The raw value of least goodness among `values` (the highest H for the entropy); NaN ignored."""
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return float("nan")
    return max(finite) if key == "entropy" else min(finite)


def _cue_rows(model, cfg, dataroot, schedule, rank: int, world: int, frames: int) -> list[dict]:
    """The raw Eq. 2 cues (None where unavailable) of `frames` training frames under `schedule`."""
    from rctad.train.frame_pass import play_training_frames

    rows = []
    for out in play_training_frames(model, cfg, dataroot, frames, min_run=16, corruption=schedule,
                                    rank=rank, world=world):
        trace = out["reliability"][0]
        rows.append({k: (None if trace.get(k) is None or not math.isfinite(float(trace[k])) else float(trace[k]))
                     for k in CUE_KEYS})
    return rows
