"""One evaluation-style pass over a few training frames, for what the end of a stage measures with
the final weights (BatchNorm statistics in precise_bn.py, RCA cue calibration in calibrate.py).

It plays `frames` key frames of the training split spread over its scenes (`spread_subset`: runs from
the start of evenly spaced scenes), in scene order, batch size 1, with the model's temporal state
carried as in evaluation. It does not touch the training stream's position or the RNG. Under DDP each
rank plays its own scenes; the padding steps of a rank that runs out (zero images, `valid=False`) are
skipped, never run through the model.
"""
from __future__ import annotations

import itertools
from typing import Iterator

import torch


def play_training_frames(model, cfg, dataroot, frames: int, *, min_run: int = 8, corruption=None,
                         rank: int = 0, world: int = 1) -> Iterator[dict]:
    """Yield the model's output on each valid frame; padding steps are not run (under SyncBatchNorm the
    caller makes the statistics rank-local first: precise_bn.local_statistics)."""
    from rctad.data.streams import spread_subset
    from rctad.pipeline import build_eval_stream, split_records
    from rctad.runtime.distributed import to_device

    device = next(model.parameters()).device
    records = spread_subset(split_records(cfg, dataroot, cfg.data.train_split), frames, min_run=min_run)
    stream = build_eval_stream(cfg, dataroot, records, batch_size=1, corruption=corruption, rank=rank, world=world)
    state = model.init_state(1)
    for batch in itertools.islice(iter(stream), frames):
        if not bool(batch["valid"].any()):
            continue
        with torch.no_grad():
            out, state = model(to_device(batch, device), state)
        yield out
