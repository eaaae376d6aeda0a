"""Multi-modal Trajectory Decoding (Eq. 11): Psi_cls, Psi_reg, Psi_stat on Z_t^m.

p^m = softmax over modes of Psi_cls(Z^m); y^m = Psi_reg(Z^m) as T waypoints (cumulative sums of
per-step displacements, so the trajectory starts at the agent); s^m = Psi_stat(Z^m) motion-state logits.
"""
from __future__ import annotations

import torch
from torch import nn


def _mlp(dim: int, out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(dim, dim), nn.ReLU(inplace=True), nn.Linear(dim, out))


class TrajectoryHeads(nn.Module):
    def __init__(self, dim: int, steps: int, states: int):
        super().__init__()
        self.steps = steps
        self.cls = nn.Sequential(nn.Linear(dim, dim), nn.ReLU(inplace=True),
                                 nn.Linear(dim, 1, bias=False))  # Psi_cls; softmax over modes: a bias is moot
        self.reg = _mlp(dim, steps * 2)  # Psi_reg
        self.stat = _mlp(dim, states)    # Psi_stat

    def forward(self, z: torch.Tensor) -> dict:
        """z (..., S, C) -> logits (..., S), traj (..., S, T, 2), state_logits (..., S, states)."""
        delta = self.reg(z).unflatten(-1, (self.steps, 2))
        return {"logits": self.cls(z).squeeze(-1), "traj": delta.cumsum(dim=-2),
                "state_logits": self.stat(z)}
