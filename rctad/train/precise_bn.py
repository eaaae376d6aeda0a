"""Precise BatchNorm statistics after a training stage (Wu & Johnson 2021, "Rethinking 'Batch' in
BatchNorm", Sec. 3.1: recompute the population statistics with the final weights instead of using
the exponential moving averages kept during training).

Why RCT-AD needs it: training streams scenes in order (rctad/data/streams.py), so consecutive steps
see the same scene and BatchNorm's moving averages (momentum 0.1, about the last 10 steps) describe
the scene that happened to be last, not the training split. Evaluation then normalises every val
scene with one training scene's statistics. Measured on the tiny preset after 3000 stage-1 steps
(mini_val, RCA off): mIoU 0.131 and mAP 0.058 with the moving averages, 0.307 and 0.152 after
recomputing them over the training split with the same weights (docs/learning-budget.md).

The pass plays `frames` training key frames spread over the split (rctad/train/frame_pass.py), no
gradients, every module in eval mode except the BatchNorm layers, which accumulate a cumulative
(equal-weight) average. Under DDP every rank
measures its own scenes and the statistics are averaged over ranks (weighted by frames). Under
SyncBatchNorm (DDP on GPUs) the layers measure each rank's own frames during the pass
(`local_statistics`: a one-rank group each), so the zero-image padding steps of a rank that ran out of
frames are neither needed nor counted. Layers frozen by `model.norm_eval` keep their (ImageNet) statistics.
"""
from __future__ import annotations

import contextlib

import torch
from torch import nn

BatchNorm = nn.modules.batchnorm._BatchNorm


@torch.no_grad()
def recompute_batchnorm_stats(model: nn.Module, cfg, dataroot, *, rank: int = 0, world: int = 1,
                              frames: int = 64) -> int:
    """Replace every trainable BatchNorm's running mean/var by its average over `frames` training
    frames; returns the number of frames played (0 when there is nothing to recompute)."""
    if cfg.model.norm_eval or frames <= 0:
        return 0
    norms = [m for m in model.modules() if isinstance(m, BatchNorm) and m.track_running_stats]
    if not norms:
        return 0
    was_training = model.training
    momenta = [m.momentum for m in norms]
    model.eval()
    for m in norms:
        m.reset_running_stats()
        m.momentum = None          # cumulative moving average: every frame weighs the same
        m.train()
    played = _play(model, cfg, dataroot, rank, world, frames)
    for m, momentum in zip(norms, momenta):
        m.momentum = momentum
    if world > 1:
        _average_over_ranks(norms, played, rank, world)
    model.train(was_training)
    return played


def _play(model, cfg, dataroot, rank: int, world: int, frames: int) -> int:
    """Run the spread training frames (frame_pass.py) with rank-local statistics; returns how many were valid."""
    from rctad.train.frame_pass import play_training_frames

    with local_statistics(model, rank, world):
        return sum(1 for _ in play_training_frames(model, cfg, dataroot, frames, rank=rank, world=world))


@contextlib.contextmanager
def local_statistics(model: nn.Module, rank: int, world: int):
    """SyncBatchNorm layers of `model` reduce over this rank alone inside the block (a one-rank process
    group: torch's SyncBatchNorm then runs plain batch_norm), their own groups restored after. Every rank
    must enter it (creating a group is collective)."""
    syncs = [m for m in model.modules() if isinstance(m, nn.SyncBatchNorm)]
    if not syncs or world == 1:
        yield
        return
    import torch.distributed as dist
    groups = [dist.new_group([r]) for r in range(world)]   # all ranks create all groups, in one order
    saved = [m.process_group for m in syncs]
    for m in syncs:
        m.process_group = groups[rank]
    try:
        yield
    finally:
        for m, group in zip(syncs, saved):
            m.process_group = group


def _average_over_ranks(norms: list[nn.Module], played: int, rank: int, world: int) -> None:
    """Frame-weighted mean over ranks (a rank without frames contributes nothing)."""
    from rctad.runtime.distributed import DistInfo, all_reduce_mean

    info = DistInfo(rank=rank, world=world, device=norms[0].running_mean.device)
    n = torch.tensor([float(played)], dtype=torch.float64, device=info.device)
    total = all_reduce_mean(n, info)                                   # mean frames per rank
    for m in norms:
        for buf in (m.running_mean, m.running_var):
            buf.copy_((all_reduce_mean(buf.double() * n, info) / total.clamp_min(1e-12)).to(buf.dtype))
