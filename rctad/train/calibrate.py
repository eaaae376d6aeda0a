"""Calibration of RCA's cues after a training stage: the median of each raw Eq. 2 cue over clean
training frames becomes the model's reference (`RCA.cue_reference`, saved with the weights), so
that a clean frame scores near 1 and R_t >= tau, and a degraded frame below (`cues.calibrate_cues`).

It plays the first `frames` key frames of the training split in scene order (no shuffle, no
corruption), in eval mode, with the state carried as in evaluation; it does not touch the training
stream's position or the RNG. Under DDP every rank measures its own scenes and the references are
averaged over ranks, so every rank holds the same buffer.
"""
from __future__ import annotations

import itertools
import math

import torch

from rctad.model.rca.module import CUE_KEYS


@torch.no_grad()
def calibrate_reliability(model, cfg, dataroot, *, rank: int = 0, world: int = 1, frames: int = 48) -> list[float] | None:
    """Measure and set the cue reference; returns it (None when the model has no RCA)."""
    from rctad.pipeline import build_eval_stream, split_records
    from rctad.train.distributed import DistInfo, all_reduce_mean

    rca = getattr(model, "rca", None)
    if rca is None:
        return None
    was_training = model.training
    rca.cue_reference.fill_(float("nan"))                      # measure the raw cues
    records = split_records(cfg, dataroot, cfg.data.train_split)
    stream = build_eval_stream(cfg, dataroot, records, batch_size=1, rank=rank, world=world)
    device = rca.cue_reference.device
    model.eval()
    state = model.init_state(1)
    values: dict[str, list[float]] = {k: [] for k in CUE_KEYS}
    for batch in itertools.islice(iter(stream), frames):
        batch = {k: v.to(device) if torch.is_tensor(v) else v for k, v in batch.items()}
        out, state = model(batch, state)
        trace = out["reliability"][0]
        for k in CUE_KEYS:
            v = trace.get(k)
            if v is not None and math.isfinite(float(v)):
                values[k].append(float(v))
    model.train(was_training)
    ref = torch.tensor([float(torch.tensor(v).median()) if v else float("nan") for v in values.values()],
                       dtype=torch.float64, device=device)
    if world > 1:
        ref = all_reduce_mean(ref, DistInfo(rank=rank, world=world, device=device))
    rca.cue_reference.copy_(ref.to(rca.cue_reference.dtype))
    return ref.tolist()
