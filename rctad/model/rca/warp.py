"""Warp(f, delta pose) of Eq. 4: move a BEV map of a past ego frame into the current ego frame.

Indexing follows rctad/geometry.py: row i runs along +x, column j along +y, cell centres at
x(i) = -range + (i + 0.5) * 2 range / H. With `align_corners=False`, grid_sample's normalised
coordinate of that centre is exactly x / range (rows) and y / range (columns), so the sampling
grid is the previous-frame position of every current cell centre divided by the range.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from rctad.geometry import BevGrid, relative_pose


def cell_centers(grid: BevGrid, device=None, dtype=torch.float32) -> torch.Tensor:
    """(H, W, 2) ego (x, y) of every cell centre of `grid`."""
    return torch.as_tensor(grid.cell_centers(), dtype=dtype, device=device)


def warp_bev(f: torch.Tensor, delta_pose: torch.Tensor, grid: BevGrid,
             return_mask: bool = False):
    """Resample f (B, C, H, W), given in the previous ego frame, onto the current ego frame.

    delta_pose (B, 4, 4) maps points of the previous ego frame into the current one
    (`rctad.geometry.relative_pose(prev, cur)`). Cells that were outside the previous grid are 0;
    with `return_mask` also returns (B, 1, H, W) with 1 where the previous grid covered the cell.
    """
    B, _, H, W = f.shape
    T = delta_pose.to(device=f.device, dtype=torch.float32)                     # (B, 4, 4)
    rot, trans = T[:, :2, :2], T[:, :2, 3]                                       # (B, 2, 2), (B, 2)
    cur = cell_centers(grid, f.device).reshape(1, H * W, 2)                      # (1, HW, 2)
    # p_prev = R^T (p_cur - t): the inverse of the (planar part of the) rigid transform.
    prev = torch.einsum("bji,bnj->bni", rot, cur - trans[:, None, :])           # (B, HW, 2)
    sample = torch.stack([prev[..., 1], prev[..., 0]], dim=-1) / grid.range      # (B, HW, 2) (u=col, v=row)
    sample = sample.reshape(B, H, W, 2).to(f.dtype)
    out = F.grid_sample(f, sample, mode="bilinear", padding_mode="zeros", align_corners=False)
    if not return_mask:
        return out
    ones = torch.ones(B, 1, H, W, device=f.device, dtype=f.dtype)
    mask = F.grid_sample(ones, sample, mode="nearest", padding_mode="zeros", align_corners=False)
    return out, mask


def delta_pose_between(ego_to_global_prev, ego_to_global_cur) -> torch.Tensor:
    """(4, 4) float32 tensor prev-ego -> current-ego from two (4, 4) ego-to-global poses (float64 math)."""
    prev = np.asarray(torch.as_tensor(ego_to_global_prev, dtype=torch.float64).cpu())
    cur = np.asarray(torch.as_tensor(ego_to_global_cur, dtype=torch.float64).cpu())
    return torch.as_tensor(relative_pose(prev, cur), dtype=torch.float32)
