"""The ego's view of the detected agents as a set (`planner.agent_set`; ours, not in the paper).

The paper's ego node meets the agents only through Eq. 10's attention over every (agent, mode) node's
learned feature. This encoder gives the ego node the geometry of the K most confident detections
directly, in its own frame: for each, (x, y) position, heading (sin, cos), velocity (vx, vy) and the
detection score, through a shared MLP, weighted by the score and max-pooled over the set (PointNet
style: order-free, any K). The idea: a 7-number input per agent might carry over between scenes where
the C-dim query features do not. It sees only what perception detected, so a blind camera rig changes
it. Tried for issue 34 on the reacting world's 8 training scenes, it did not make the planner brake for
what it sees (docs/shipped-model.md); off by default.
"""
from __future__ import annotations

import torch
from torch import nn

POSITION_SCALE = 40.0   # m: the BEV half-range of the shipped presets
LATERAL_SCALE = 10.0    # m
SPEED_SCALE = 10.0      # m/s


class AgentSetEncoder(nn.Module):
    def __init__(self, dim: int, k: int = 16, hidden: int = 64):
        super().__init__()
        self.k = k
        self.enc = nn.Sequential(nn.Linear(7, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, hidden),
                                 nn.ReLU(inplace=True), nn.Linear(hidden, dim))
        nn.init.zeros_(self.enc[-1].weight)   # starts as no input: an untrained planner is unchanged
        nn.init.zeros_(self.enc[-1].bias)

    def forward(self, boxes: torch.Tensor, scores: torch.Tensor) -> torch.Tensor:
        """boxes (B, Q, 9) ego frame (x, y, z, w, l, h, yaw, vx, vy), scores (B, Q) in [0, 1] -> (B, C)."""
        if boxes.shape[1] == 0:
            return boxes.new_zeros(boxes.shape[0], self.enc[-1].out_features)
        s, idx = scores.detach().topk(min(self.k, scores.shape[1]), dim=1)              # (B, K)
        b = boxes.detach().gather(1, idx[..., None].expand(-1, -1, boxes.shape[-1]))     # (B, K, 9)
        geo = torch.cat([b[..., 0:1] / POSITION_SCALE, b[..., 1:2] / LATERAL_SCALE, b[..., 6:7].sin(),
                         b[..., 6:7].cos(), b[..., 7:9] / SPEED_SCALE, s[..., None]], -1)   # (B, K, 7)
        return (self.enc(geo.to(self.enc[0].weight.dtype)) * s[..., None]).max(dim=1).values   # (B, C)
