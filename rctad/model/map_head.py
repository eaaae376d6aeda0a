"""Vector map head: one query per polyline (MapTR-style set prediction on the shared BEV).

Learned map queries run `MapParams.decoder_layers` transformer layers (self-attention, multi-head
cross-attention to the flattened BEV with its positional encoding, FFN) and predict a class over
MAP_CLASSES (ped_crossing, divider, boundary) and `MapParams.points` points per polyline, in
normalised coordinates (sigmoid) that are scaled to the map range: x in [-Rx, Rx] (longitudinal),
y in [-Ry, Ry] (lateral), (Rx, Ry) = MapParams.range_xy, in the ego frame.
"""
from __future__ import annotations

import torch
from torch import nn

from rctad.config import MAP_CLASSES
from rctad.model.bev_encoder import sinusoidal_embedding_2d
from rctad.model.det_head import mlp
from rctad.model.params import MapParams


class MapDecoderLayer(nn.Module):
    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.cross_attn = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.ffn = mlp(dim, dim * 2, dim)
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(dim), nn.LayerNorm(dim), nn.LayerNorm(dim)

    def forward(self, q, q_pos, mem, mem_pos):
        x = q + q_pos
        q = self.norm1(q + self.self_attn(x, x, q, need_weights=False)[0])
        q = self.norm2(q + self.cross_attn(q + q_pos, mem + mem_pos, mem, need_weights=False)[0])
        return self.norm3(q + self.ffn(q))


class MapHead(nn.Module):
    """forward(bev (B, C, Hb, Wb)) -> dict(map_logits (B, M, 3), map_points (B, M, P, 2) ego metres,
    map_points_norm (B, M, P, 2) in [0, 1], map_feats (B, M, C))."""

    def __init__(self, p: MapParams):
        super().__init__()
        dim, grid = p.embed, p.grid
        self.points = p.points
        self.queries = nn.Embedding(p.num_queries, dim)
        self.query_pos = nn.Embedding(p.num_queries, dim)
        self.layers = nn.ModuleList(MapDecoderLayer(dim, p.heads) for _ in range(p.decoder_layers))
        self.cls_head = nn.Linear(dim, len(MAP_CLASSES))
        self.pts_head = mlp(dim, dim, self.points * 2)
        nn.init.constant_(self.cls_head.bias, -4.6)  # prior 0.01
        unit = (torch.as_tensor(grid.cell_centers(), dtype=torch.float32).view(-1, 2) + grid.range) / (
            2 * grid.range)
        self.register_buffer("bev_pos", sinusoidal_embedding_2d(unit, dim), persistent=False)
        rx, ry = p.range_xy
        self.register_buffer("extent", torch.tensor([rx, ry], dtype=torch.float32), persistent=False)

    def to_metres(self, norm: torch.Tensor) -> torch.Tensor:
        """[0, 1] -> ego metres, x in [-Rx, Rx], y in [-Ry, Ry]."""
        return (norm * 2 - 1) * self.extent

    def forward(self, bev: torch.Tensor) -> dict:
        b = bev.shape[0]
        mem = bev.flatten(2).transpose(1, 2)                                 # (B, HbWb, C)
        mem_pos = self.bev_pos.unsqueeze(0)
        q = self.queries.weight.unsqueeze(0).expand(b, -1, -1)               # (B, M, C)
        q_pos = self.query_pos.weight.unsqueeze(0)
        for layer in self.layers:
            q = layer(q, q_pos, mem, mem_pos)
        norm = self.pts_head(q).view(b, q.shape[1], self.points, 2).sigmoid()  # (B, M, P, 2)
        return dict(map_logits=self.cls_head(q), map_points=self.to_metres(norm), map_points_norm=norm,
                    map_feats=q)
