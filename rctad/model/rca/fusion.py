"""Reliability-weighted fusion (Eq. 7) and channel attention (Eq. 8), the last step of Algorithm 1."""
from __future__ import annotations

import torch
from torch import nn


def fusion_weights(reliabilities: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Eq. 7 weights: omega_i = R_i / sum_j R_j over N members (N,); all zero -> uniform."""
    total = reliabilities.sum()
    if float(total) <= eps:
        return torch.full_like(reliabilities, 1.0 / reliabilities.numel())
    return reliabilities / total


def reliability_fusion(features: torch.Tensor, reliabilities: torch.Tensor) -> torch.Tensor:
    """Eq. 7: F_fused = sum_i omega_i f^i.  features (N, C, H, W), reliabilities (N,) -> (C, H, W).

    RCA passes the current accepted feature with R_t and the memory members with their
    decay-weighted reliability R_i * w_i (Eq. 5 text), all warped to the current ego frame.
    """
    w = fusion_weights(reliabilities.to(features.dtype))                           # (N,)
    return torch.einsum("n,nchw->chw", w, features)


class ChannelAttention(nn.Module):
    """Eq. 8: F_final = CA(F_fused, f_t), squeeze-and-excitation style over both inputs.

    Squeeze: per-channel means of F_fused and of |F_fused - f_t| (how much each channel changed
    against memory), (2C,). Excite: Linear(2C, C/r) -> ReLU -> Linear(C/r, C) -> sigmoid gives a
    per-channel gate a in (0, 1). Output a * F_fused + (1 - a) * f_t: channels that stay consistent
    over time keep the fused memory, unstable ones lean on the current frame. When memory is empty
    (F_fused == f_t) the output equals f_t exactly.
    """

    def __init__(self, channels: int, reduction: int = 4):
        super().__init__()
        hidden = max(channels // reduction, 4)
        self.mlp = nn.Sequential(nn.Linear(2 * channels, hidden), nn.ReLU(inplace=True),
                                 nn.Linear(hidden, channels))

    def gate(self, fused: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) x2 -> (B, C, 1, 1) gate a."""
        squeeze = torch.cat([fused.mean(dim=(2, 3)), (fused - current).abs().mean(dim=(2, 3))], dim=1)
        return torch.sigmoid(self.mlp(squeeze))[:, :, None, None]

    def forward(self, fused: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
        a = self.gate(fused, current)                                               # (B, C, 1, 1)
        return a * fused + (1.0 - a) * current
