"""Detection and Segmentation Head (paper Section III-D, Eq. 13 and Eq. 14).

Detection: a CenterPoint-style dense branch (class heatmap + per-cell box regression, an auxiliary
target that converges fast) whose top-k cells seed the query decoder (two-stage query selection); each
query starts from the dense branch's class logits and box at its seed and every decoder layer refines
them as residuals (`dense_prior_code`, `dense_prior_logits`, as two-stage Deformable DETR refines its
proposals).
Tracked instances of the previous frame enter as extra queries carrying their motion embedding m
(Eq. 13: q' = Attn(q + phi(m))), so a track query can keep its id. Each decoder layer runs
self-attention over all queries, deformable cross-attention into the BEV around each query's
reference point, and an FFN, then refines the box from that reference (iterative refinement).
Segmentation: Eq. 14 on the same BEV.

Boxes are regressed as (dx, dy in cells, z, log w, log l, log h, sin yaw, cos yaw, vx, vy) and decoded to
the 9-vector (x, y, z, w, l, h, yaw, vx, vy) of docs/interfaces.md.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from rctad.config import DETECTION_CLASSES, SEG_CLASSES
from rctad.model.bev_encoder import deformable_sample, sinusoidal_embedding_2d
from rctad.model.params import DetSegParams

NUM_CLASSES = len(DETECTION_CLASSES)
BOX_CODE = 10          # dx, dy, z, log w, log l, log h, sin, cos, vx, vy
INVALID_LOGIT = -30.0  # class logit given to empty track slots (sigmoid ~ 1e-13)


def mlp(dim_in: int, dim_hidden: int, dim_out: int, layers: int = 2) -> nn.Sequential:
    mods: list[nn.Module] = []
    d = dim_in
    for _ in range(layers - 1):
        mods += [nn.Linear(d, dim_hidden), nn.ReLU(inplace=True)]
        d = dim_hidden
    mods.append(nn.Linear(d, dim_out))
    return nn.Sequential(*mods)


def segmentation_head(dim: int, num_classes: int = len(SEG_CLASSES)) -> nn.Sequential:
    """Eq. 14: Y_seg = Conv1x1(ReLU(BN(Conv3x3(F_BEV)))), (B, C, Hb, Wb) -> (B, 6, Hb, Wb)."""
    head = nn.Sequential(nn.Conv2d(dim, dim, 3, padding=1, bias=False), nn.BatchNorm2d(dim),
                         nn.ReLU(inplace=True), nn.Conv2d(dim, num_classes, 1))
    nn.init.constant_(head[-1].bias, -2.0)
    return head


def decode_boxes(code: torch.Tensor, ref_xy: torch.Tensor, cell_size: torch.Tensor) -> torch.Tensor:
    """code (..., 10) relative to ref_xy (..., 2) metres -> boxes (..., 9) x, y, z, w, l, h, yaw, vx, vy."""
    xy = ref_xy + code[..., 0:2] * cell_size
    wlh = code[..., 3:6].clamp(-5.0, 4.0).exp()
    yaw = torch.atan2(code[..., 6], code[..., 7])
    return torch.cat([xy, code[..., 2:3], wlh, yaw.unsqueeze(-1), code[..., 8:10]], dim=-1)


def encode_boxes(boxes: torch.Tensor, ref_xy: torch.Tensor, cell_size: torch.Tensor) -> torch.Tensor:
    """Inverse of `decode_boxes`: boxes (..., 9) relative to ref_xy (..., 2) -> code (..., 10)."""
    dxy = (boxes[..., 0:2] - ref_xy) / cell_size
    wlh = boxes[..., 3:6].clamp(min=1e-3).log()
    yaw = boxes[..., 6:7]
    return torch.cat([dxy, boxes[..., 2:3], wlh, yaw.sin(), yaw.cos(), boxes[..., 7:9]], dim=-1)


class BevDeformableAttention(nn.Module):
    """Queries sample the BEV map at learned offsets around their reference point (single level)."""

    def __init__(self, dim: int, heads: int, points: int, bev_range: float):
        super().__init__()
        self.heads, self.points, self.range = heads, points, bev_range
        self.offsets = nn.Linear(dim, heads * points * 2)
        self.attn = nn.Linear(dim, heads * points)
        self.value_proj = nn.Linear(dim, dim)
        self.out_proj = nn.Linear(dim, dim)
        nn.init.zeros_(self.offsets.weight)
        nn.init.uniform_(self.offsets.bias, -1.0, 1.0)
        nn.init.zeros_(self.attn.weight)
        nn.init.zeros_(self.attn.bias)

    def forward(self, query: torch.Tensor, ref_xy: torch.Tensor, bev: torch.Tensor) -> torch.Tensor:
        """query (B, Q, C); ref_xy (B, Q, 2) ego metres; bev (B, C, Hb, Wb) -> (B, Q, C)."""
        b, q, c = query.shape
        hb, wb = bev.shape[-2:]
        h, p = self.heads, self.points
        # grid_sample: x indexes the last (column = +y) axis, y the row (+x) axis
        ref = torch.stack([ref_xy[..., 1], ref_xy[..., 0]], -1) / self.range          # (B, Q, 2) in [-1, 1]
        cell = query.new_tensor([2.0 / wb, 2.0 / hb])
        off = self.offsets(query).view(b, q, h, 1, p, 2) * cell
        locs = ref[:, :, None, None, None, :] + off                                     # (B, Q, h, 1, P, 2)
        aw = self.attn(query).view(b, q, h, p).softmax(-1).view(b, q, h, 1, p)
        value = self.value_proj(bev.flatten(2).transpose(1, 2)).transpose(1, 2).reshape(b, h, c // h, hb, wb)
        return self.out_proj(deformable_sample([value], locs, aw))


class DecoderLayer(nn.Module):
    def __init__(self, dim: int, heads: int, points: int, bev_range: float):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.cross_attn = BevDeformableAttention(dim, heads, points, bev_range)
        self.ffn = mlp(dim, dim * 2, dim)
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(dim), nn.LayerNorm(dim), nn.LayerNorm(dim)

    def forward(self, q, pos, ref_xy, bev, key_padding_mask):
        x = q + pos
        q = self.norm1(q + self.self_attn(x, x, q, key_padding_mask=key_padding_mask, need_weights=False)[0])
        q = self.norm2(q + self.cross_attn(q + pos, ref_xy, bev))
        return self.norm3(q + self.ffn(q))


class MotionGuidedFusion(nn.Module):
    """Eq. 13: q' = Attn(q + phi(m)).

    m (B, K, C) are the motion embeddings of the previous frame's tracked instances; phi is a learned
    projection. The track queries carry q + phi(m) (detection queries have no m) and one self-attention
    over the union lets every detection query see the motion context before decoding."""

    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.phi = mlp(dim, dim, dim)
        self.attn = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.norm = nn.LayerNorm(dim)

    def forward(self, q_det, q_track, m, pos, key_padding_mask):
        """q_det (B, Qd, C); q_track, m (B, K, C); pos (B, Qd+K, C) -> (B, Qd+K, C)."""
        q = torch.cat([q_det, q_track + self.phi(m)], dim=1)
        x = q + pos
        return self.norm(q + self.attn(x, x, q, key_padding_mask=key_padding_mask, need_weights=False)[0])


class DetSegHead(nn.Module):
    """forward(bev (B, C, Hb, Wb), track_queries (B, K, C) | None, track_mask (B, K) bool | None,
    track_boxes (B, K, 9) | None: the tracked instances propagated into the current frame) -> dict:
      det_logits (B, Q, 10), det_boxes (B, Q, 9), query_feats (B, Q, C), query_valid (B, Q) bool,
      track_slot (B, Q) long (index k of the track query a row came from, -1 for detection queries),
      det_logits_layers / det_boxes_layers / det_codes_layers (L, B, Q, ...) per decoder layer (deep
      supervision) and det_refs_layers (L, B, Q, 2) the reference xy each layer's code is relative to,
      heatmap (B, 10, Hb, Wb) logits, dense_boxes (B, 10, Hb, Wb) box code per cell, seg_logits (B, 6, Hb, Wb).
    Q = num_queries (or Hb*Wb if smaller) + K.
    """

    def __init__(self, p: DetSegParams):
        super().__init__()
        dim, self.range, self.hw = p.embed, p.grid.range, tuple(p.grid.hw)
        self.num_queries = min(p.num_queries, self.hw[0] * self.hw[1])
        self.heatmap = nn.Sequential(nn.Conv2d(dim, dim, 3, padding=1), nn.ReLU(inplace=True),
                                     nn.Conv2d(dim, NUM_CLASSES, 1))
        nn.init.constant_(self.heatmap[-1].bias, -math.log((1 - 0.1) / 0.1))
        self.dense_reg = nn.Sequential(nn.Conv2d(dim, dim, 3, padding=1), nn.ReLU(inplace=True),
                                       nn.Conv2d(dim, BOX_CODE, 1))
        self.pos_mlp = mlp(dim, dim, dim)
        self.class_embed = nn.Embedding(NUM_CLASSES, dim)
        self.fusion = MotionGuidedFusion(dim, p.heads)
        self.layers = nn.ModuleList(DecoderLayer(dim, p.heads, p.points, self.range)
                                    for _ in range(p.decoder_layers))
        self.cls_heads = nn.ModuleList(nn.Linear(dim, NUM_CLASSES) for _ in range(p.decoder_layers))
        self.reg_heads = nn.ModuleList(mlp(dim, dim, BOX_CODE) for _ in range(p.decoder_layers))
        for cls_head, reg_head in zip(self.cls_heads, self.reg_heads):
            nn.init.zeros_(cls_head.bias)           # residuals on the dense prior (`dense_prior`)
            nn.init.normal_(reg_head[-1].weight, std=1e-3)    # near zero: the first boxes are the dense ones
            nn.init.zeros_(reg_head[-1].bias)
        self.seg_head = segmentation_head(dim)
        cell = torch.tensor([2 * self.range / self.hw[0], 2 * self.range / self.hw[1]])
        self.register_buffer("cell_size", cell, persistent=False)

    def cell_centres(self, idx: torch.Tensor) -> torch.Tensor:
        """Flat cell indices (...) -> ego (x, y) of their centres (..., 2)."""
        rows, cols = idx // self.hw[1], idx % self.hw[1]
        return (torch.stack([rows, cols], -1).to(self.cell_size.dtype) + 0.5) * self.cell_size - self.range

    def position_embedding(self, xy: torch.Tensor) -> torch.Tensor:
        unit = ((xy + self.range) / (2 * self.range)).clamp(0.0, 1.0)
        return self.pos_mlp(sinusoidal_embedding_2d(unit, self.pos_mlp[0].in_features))

    def select_queries(self, bev, heat):
        """Two-stage query selection: top-k cells of the heatmap, local peaks first.
        -> content (B, Qd, C), ref_xy (B, Qd, 2), cell idx (B, Qd)."""
        prob = heat.detach().sigmoid()
        score, label = prob.max(1)                                           # (B, Hb, Wb)
        peak = score == F.max_pool2d(score.unsqueeze(1), 3, stride=1, padding=1).squeeze(1)
        rank = (score + peak.to(score.dtype)).flatten(1)                     # peaks outrank the rest
        idx = rank.topk(self.num_queries, dim=1).indices                     # (B, Qd)
        flat = bev.flatten(2).transpose(1, 2)                                # (B, HbWb, C)
        content = flat.gather(1, idx.unsqueeze(-1).expand(-1, -1, flat.shape[-1]))
        content = content + self.class_embed(label.flatten(1).gather(1, idx))
        return content, self.cell_centres(idx), idx

    def sample_at(self, bev, xy, padding: str = "zeros"):
        """Bilinear value of a BEV map (B, C, Hb, Wb) at ego points xy (B, K, 2) -> (B, K, C)."""
        grid = torch.stack([xy[..., 1], xy[..., 0]], -1) / self.range             # (B, K, 2)
        s = F.grid_sample(bev.float(), grid.unsqueeze(2).float(), mode="bilinear", padding_mode=padding,
                          align_corners=False)                               # (B, C, K, 1)
        return s.squeeze(-1).transpose(1, 2)

    def dense_prior_code(self, dense, idx, track_boxes):
        """The box code each query starts from (two-stage query selection; the decoder refines it as
        residuals): the dense box code of its seed cell, or a track's own propagated box.
        dense (B, 10, Hb, Wb), idx (B, Qd), track_boxes (B, K, 9) -> (B, Qd + K, 10) fp32, detached."""
        flat = dense.detach().float().flatten(2).transpose(1, 2)                 # (B, HbWb, 10)
        det_code = flat.gather(1, idx.unsqueeze(-1).expand(-1, -1, BOX_CODE))
        trk_code = encode_boxes(track_boxes.float(), track_boxes[..., :2].float(), self.cell_size.float())
        return torch.cat([det_code, trk_code], 1)

    def dense_prior_logits(self, heat, ref):
        """The class logits a query starts from in each layer: the dense heatmap (detached) at its current
        reference, (B, 10, Hb, Wb), (B, Q, 2) -> (B, Q, 10) fp32 (a seed cell's centre reads that cell)."""
        return self.sample_at(heat.detach(), ref, "border")

    def forward(self, bev, track_queries=None, track_mask=None, track_boxes=None) -> dict:
        b, c = bev.shape[:2]
        heat = self.heatmap(bev)                                             # (B, 10, Hb, Wb)
        dense = self.dense_reg(bev)                                          # (B, 10, Hb, Wb)
        content, ref_det, idx = self.select_queries(bev, heat)
        if track_queries is None:
            track_queries = bev.new_zeros(b, 0, c)
        k = track_queries.shape[1]
        if track_mask is None:
            track_mask = torch.ones(b, k, dtype=torch.bool, device=bev.device)
        if track_boxes is None:
            track_boxes = bev.new_zeros(b, k, 9)
        track_boxes = track_boxes.float().detach()
        ref = torch.cat([ref_det, track_boxes[..., :2]], 1).detach()        # (B, Q, 2)
        valid = torch.cat([torch.ones_like(ref_det[..., 0], dtype=torch.bool), track_mask.bool()], 1)
        pos = self.position_embedding(ref)
        base = self.dense_prior_code(dense, idx, track_boxes)               # (B, Q, 10)
        q = self.fusion(content, self.sample_at(bev, track_boxes), track_queries.to(bev.dtype), pos, ~valid)
        logits_l, boxes_l, codes_l, refs_l = [], [], [], []
        for layer, cls_head, reg_head in zip(self.layers, self.cls_heads, self.reg_heads):
            q = layer(q, pos, ref, bev, ~valid)
            code = base + reg_head(q).float()                                # (B, Q, 10) fp32
            boxes = decode_boxes(code, ref, self.cell_size)
            logits = self.dense_prior_logits(heat, ref) + cls_head(q).float()
            logits = logits.masked_fill(~valid.unsqueeze(-1), INVALID_LOGIT)
            logits_l.append(logits)
            boxes_l.append(boxes)
            codes_l.append(code)
            refs_l.append(ref)
            ref = boxes[..., :2].detach()
            base = torch.cat([torch.zeros_like(code[..., :2]), code[..., 2:]], -1).detach()  # next layer: from here
            pos = self.position_embedding(ref)
        slot = torch.arange(k, device=bev.device).expand(b, k)
        track_slot = torch.cat([torch.full_like(ref_det[..., 0], -1, dtype=torch.long), slot], 1)
        return dict(det_logits=logits_l[-1], det_boxes=boxes_l[-1], query_feats=q, query_valid=valid,
                    track_slot=track_slot, det_logits_layers=torch.stack(logits_l),
                    det_boxes_layers=torch.stack(boxes_l), det_codes_layers=torch.stack(codes_l),
                    det_refs_layers=torch.stack(refs_l), heatmap=heat, dense_boxes=dense,
                    seg_logits=self.seg_head(bev))
