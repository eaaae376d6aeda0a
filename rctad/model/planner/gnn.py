"""Spatial Interaction Reasoning (Eq. 10): Z_t^m = CrossGNN(TempGNN(H_t^m, A), M_map).

Both are attention-based graph layers on a fully connected graph whose edges carry the relative
position of the two nodes: the attention logit of node i to node j gets a learned per-head bias
phi(p_j - p_i) (positions in ego metres / range), keys can be masked (absent agents).
TempGNN: every (node, mode) feature of the agents and the ego attends to the agent/ego features A;
CrossGNN: the same to the map element features M_map at their polyline centroids.
"""
from __future__ import annotations

import torch
from torch import nn


class GraphAttention(nn.Module):
    """One graph-attention layer with relative-position edge bias, residual, LayerNorm and FFN."""

    def __init__(self, dim: int, heads: int, scale: float):
        super().__init__()
        self.heads, self.scale = heads, scale
        self.attn = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.edge = nn.Sequential(nn.Linear(2, 32), nn.ReLU(inplace=True), nn.Linear(32, heads))
        self.norm1, self.norm2 = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.ffn = nn.Sequential(nn.Linear(dim, 2 * dim), nn.ReLU(inplace=True), nn.Linear(2 * dim, dim))

    def forward(self, q: torch.Tensor, q_xy: torch.Tensor, kv: torch.Tensor, kv_xy: torch.Tensor,
                kv_mask: torch.Tensor | None = None) -> torch.Tensor:
        """q (B, Nq, C) at q_xy (B, Nq, 2); kv (B, Nk, C) at kv_xy (B, Nk, 2); kv_mask (B, Nk) True = valid."""
        b, nq, _ = q.shape
        rel = (kv_xy[:, None, :, :] - q_xy[:, :, None, :]) / self.scale             # (B, Nq, Nk, 2)
        bias = self.edge(rel).permute(0, 3, 1, 2)                                    # (B, H, Nq, Nk)
        if kv_mask is not None:
            bias = bias.masked_fill(~kv_mask[:, None, None, :], float("-inf"))
        bias = bias.reshape(b * self.heads, nq, -1)
        out, _ = self.attn(q, kv, kv, attn_mask=bias.to(q.dtype), need_weights=False)
        x = self.norm1(q + out)
        return self.norm2(x + self.ffn(x))


class InteractionGNN(nn.Module):
    """Eq. 10: `layers` rounds of TempGNN (over agents + ego) then CrossGNN (over map elements)."""

    def __init__(self, dim: int, heads: int, layers: int, scale: float):
        super().__init__()
        self.temp = nn.ModuleList(GraphAttention(dim, heads, scale) for _ in range(layers))
        self.cross = nn.ModuleList(GraphAttention(dim, heads, scale) for _ in range(layers))

    def forward(self, h, h_xy, agents, agents_xy, agents_mask, map_feats, map_xy):
        """h (B, N, C) node-mode features at h_xy; agents (B, Na, C) with mask (B, Na); map (B, M, C)."""
        for temp, cross in zip(self.temp, self.cross):
            h = temp(h, h_xy, agents, agents_xy, agents_mask)                         # TempGNN(H, A)
            if map_feats is not None and map_feats.shape[1]:
                h = cross(h, h_xy, map_feats, map_xy)                                 # CrossGNN(., M_map)
        return h
