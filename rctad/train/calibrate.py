"""Calibration of RCA's cues after a training stage (two points per cue, `cues.calibrate_cues`):
- the reference: the `train.cue_reference_quantile` quantile (default 0.05) of each Eq. 2 cue's goodness (the
  cue; 1 - H for the entropy) over clean training frames (`RCA.cue_reference`), so that 95 % of the
  clean training frames score 1 on each cue (the median, 0.5, put half of them below 1 on every cue,
  and with tau 0.85 only 35 % of the clean val frames of the first shipped model passed);
- the floor: the median over the same frames with every camera black (`camera_crash`), i.e. what the
  cue reads when the images carry no signal (`RCA.cue_floor`).
Both are buffers saved with the weights. A clean frame then scores 1 on every cue (R_t >= tau)
and a frame without signal near 0, with degraded frames in between.

It plays 48 training key frames spread over the split in eval mode (rctad/train/frame_pass.py; the
black frames need no RNG; `train.calibration_frames`). The black frames of one camera rig are one and
the same input, so the floor pass runs the image encoder once per distinct input (an EncoderCache,
rctad/runtime/encoder_cache.py; bit-identical on the CPU, tests/test_calibrate.py). Under DDP every rank measures its own scenes and the values are averaged
over the ranks that measured the cue (`mean_over_measuring_ranks`: with more ranks than calibration
scenes the empty ranks' NaN medians are left out), so every rank holds the same buffers.
"""
from __future__ import annotations

import contextlib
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
    ref = _cue_quantiles(model, cfg, dataroot, None, rank, world, frames, cfg.train.cue_reference_quantile)
    with encoder_runs_once_per_input(model):
        floor = _cue_quantiles(model, cfg, dataroot, Schedule.parse(type="camera_crash", severity="5"), rank, world,
                               frames, 0.5)
    model.train(was_training)
    rca.cue_reference.copy_(ref.to(rca.cue_reference.dtype))
    rca.cue_floor.copy_(floor.to(rca.cue_floor.dtype))
    return {"reference": dict(zip(CUE_KEYS, ref.tolist())), "floor": dict(zip(CUE_KEYS, floor.tolist()))}


@contextlib.contextmanager
def encoder_runs_once_per_input(model):
    """Inside, the model's encoder outputs come from a cache of its own (the one set before, e.g. a
    frozen-encoder stage's, is put back after)."""
    from rctad.runtime.encoder_cache import EncoderCache

    saved, model.encoder_cache = model.encoder_cache, EncoderCache()
    try:
        yield model.encoder_cache
    finally:
        model.encoder_cache = saved


def goodness_quantile(values: list[float], key: str, q: float) -> float:
    """The raw cue value at goodness quantile q: the q quantile of the cue, the 1 - q quantile of the
    entropy H (whose goodness is 1 - H); linear interpolation (torch.quantile). NaN for no values."""
    if not values:
        return float("nan")
    return float(torch.tensor(values, dtype=torch.float64).quantile(1.0 - q if key == "entropy" else q))


def _cue_quantiles(model, cfg, dataroot, schedule, rank: int, world: int, frames: int, q: float) -> torch.Tensor:
    """(5,) goodness quantile q of each raw cue over `frames` training frames (averaged over ranks)."""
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
    med = torch.tensor([goodness_quantile(v, k, q) for k, v in values.items()], dtype=torch.float64, device=device)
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
