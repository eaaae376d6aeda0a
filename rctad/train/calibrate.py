"""Calibration of RCA's cues after a training stage (two points per cue, `cues.calibrate_cues`):
- the reference: the median of each raw Eq. 2 cue over clean training frames (`RCA.cue_reference`);
- the floor: the median over the same frames with every camera black (`camera_crash`), i.e. what the
  cue reads when the images carry no signal (`RCA.cue_floor`).
Both are buffers saved with the weights. A clean frame then scores near 1 on every cue (R_t >= tau)
and a frame without signal near 0, with degraded frames in between.

It plays 48 training key frames spread over the split in eval mode (rctad/train/frame_pass.py; the
black frames need no RNG). Under DDP every rank measures its own scenes and the values are averaged
over the ranks that measured the cue (`mean_over_measuring_ranks`: with more ranks than calibration
scenes the empty ranks' NaN medians are left out), so every rank holds the same buffers.
"""
from __future__ import annotations

import math

import torch

from rctad.model.rca.module import CUE_KEYS


@torch.no_grad()
def calibrate_reliability(model, cfg, dataroot, *, rank: int = 0, world: int = 1, frames: int = 48) -> dict | None:
    """Measure and set the cue reference and floor; returns both (None when the model has no RCA)."""
    from rctad.corruptions.schedule import Schedule

    rca = getattr(model, "rca", None)
    if rca is None:
        return None
    was_training = model.training
    rca.cue_reference.fill_(float("nan"))                      # measure the raw cues
    rca.cue_floor.fill_(float("nan"))
    model.eval()
    ref = _median_cues(model, cfg, dataroot, None, rank, world, frames)
    floor = _median_cues(model, cfg, dataroot, Schedule.parse(type="camera_crash", severity="5"), rank, world, frames)
    model.train(was_training)
    rca.cue_reference.copy_(ref.to(rca.cue_reference.dtype))
    rca.cue_floor.copy_(floor.to(rca.cue_floor.dtype))
    return {"reference": dict(zip(CUE_KEYS, ref.tolist())), "floor": dict(zip(CUE_KEYS, floor.tolist()))}


def _median_cues(model, cfg, dataroot, schedule, rank: int, world: int, frames: int) -> torch.Tensor:
    """(5,) median of each raw cue over `frames` training frames (averaged over ranks)."""
    from rctad.runtime.distributed import DistInfo
    from rctad.train.frame_pass import play_training_frames

    device = model.rca.cue_reference.device
    values: dict[str, list[float]] = {k: [] for k in CUE_KEYS}
    for out in play_training_frames(model, cfg, dataroot, frames, min_run=16, corruption=schedule,
                                    rank=rank, world=world):
        trace = out["reliability"][0]
        for k in CUE_KEYS:
            v = trace.get(k)
            if v is not None and math.isfinite(float(v)):
                values[k].append(float(v))
    med = torch.tensor([float(torch.tensor(v).median()) if v else float("nan") for v in values.values()],
                       dtype=torch.float64, device=device)
    if world > 1:
        med = mean_over_measuring_ranks(med, DistInfo(rank=rank, world=world, device=device))
    return med


def mean_over_measuring_ranks(values: torch.Tensor, info) -> torch.Tensor:
    """(K,) per-rank values, NaN where a rank measured nothing -> the mean over the ranks that did
    (NaN only where none did). Equal to the plain mean over ranks when every rank measured."""
    from rctad.runtime.distributed import all_reduce_sum

    have = torch.isfinite(values)
    total = all_reduce_sum(torch.where(have, values, torch.zeros_like(values)), info)
    count = all_reduce_sum(have.to(values.dtype), info)
    return torch.where(count > 0, total / count.clamp_min(1.0), torch.full_like(values, float("nan")))
