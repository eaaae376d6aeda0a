"""Feature Pyramid Network neck (Lin et al., 2017): the `Neck` of Eq. 1.

Lateral 1x1 convs bring every backbone level to `out_channels`, a top-down pass adds each coarser
level (nearest upsampling) into the finer one, and a 3x3 conv smooths each output. The outputs are the
`num_outs` finest levels (the BEV encoder samples those); when `num_outs` exceeds the inputs, extra
coarser levels come from stride-2 3x3 convs on the coarsest output.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class FPN(nn.Module):
    def __init__(self, in_channels: list[int] | tuple[int, ...], out_channels: int, num_outs: int):
        super().__init__()
        if num_outs < 1:
            raise ValueError(f"FPN num_outs must be >= 1, got {num_outs}")
        self.num_ins, self.num_outs = len(in_channels), num_outs
        self.lateral = nn.ModuleList(nn.Conv2d(c, out_channels, 1) for c in in_channels)
        n_smooth = min(num_outs, self.num_ins)
        self.smooth = nn.ModuleList(nn.Conv2d(out_channels, out_channels, 3, padding=1) for _ in range(n_smooth))
        self.extra = nn.ModuleList(
            nn.Conv2d(out_channels, out_channels, 3, stride=2, padding=1)
            for _ in range(max(0, num_outs - self.num_ins)))
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, feats: list[torch.Tensor]) -> list[torch.Tensor]:
        """feats: finest first, (N, C_k, H_k, W_k) -> list of num_outs maps (N, out_channels, H_k, W_k)."""
        lat = [conv(f) for conv, f in zip(self.lateral, feats)]
        for k in range(len(lat) - 1, 0, -1):  # top-down
            lat[k - 1] = lat[k - 1] + F.interpolate(lat[k], size=lat[k - 1].shape[-2:], mode="nearest")
        outs = [conv(lat[k]) for k, conv in enumerate(self.smooth)]
        for conv in self.extra:
            outs.append(conv(F.relu(outs[-1]) if len(outs) > self.num_ins else outs[-1]))
        return outs
