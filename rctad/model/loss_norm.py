"""Loss normalisers that make data-parallel training equal to one process on the global batch.

Under DistributedDataParallel each rank computes its loss on its own share of the global batch and DDP
*averages* the gradients over the W ranks. A loss of the form S / N, a sum S over items (GT boxes, heatmap
peaks, polylines, valid slots, masked cells) divided by their count N, is only decomposed correctly if
every rank divides its local sum S_r by the same global quantity N / W, where N = sum_r N_r:

    mean_r [ S_r / (N / W) ] = sum_r S_r / N = S / N,

the single-process loss on the global batch (the normalisation DETR uses for its box count). Dividing
by the local N_r instead weights the items of a sparse rank more than those of a dense one, so both the
gradients and the values differ from one process. Hence every count normaliser in the model's losses
goes through `global_count`. The per-rank loss value is then the rank's share scaled by W; the value
equal to the one-process loss is its mean over ranks (what the training loop must log).

Terms that are nonlinear in batch sums (a soft dice over the whole batch) cannot be decomposed this
way; they are computed per sample and normalised by the global count of samples instead.

Every call is a collective when torch.distributed is initialised: every rank must call it the same
number of times in the same order, also when its local count is zero (no early return before it).
"""
from __future__ import annotations

import torch
import torch.distributed as dist


def _distributed() -> bool:
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def global_count(n: torch.Tensor | float, device: torch.device | str | None = None) -> torch.Tensor:
    """The normaliser for a local count `n`: max(1, sum of n over ranks) / world size.

    World size 1 (or torch.distributed not initialised): max(1, n), the usual guard against an empty
    batch. The clamp is applied to the global sum before the division, so that the mean over ranks of
    S_r / global_count(N_r) is exactly S / max(1, N) of one process, also when 0 < N < W.
    `n`: a scalar tensor or number (detached; no gradient flows through a count); `device`: where the
    result lives when `n` is a number (NCCL reduces only CUDA tensors). Returns a float32 scalar tensor.
    """
    if isinstance(n, torch.Tensor):
        count = n.detach().to(dtype=torch.float32).reshape(())
        if device is not None:
            count = count.to(device)
    else:
        count = torch.tensor(float(n), dtype=torch.float32, device=device)
    if not _distributed():
        return count.clamp(min=1.0)
    count = count.clone()
    dist.all_reduce(count, op=dist.ReduceOp.SUM)
    return count.clamp(min=1.0) / dist.get_world_size()
