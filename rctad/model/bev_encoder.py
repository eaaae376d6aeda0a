"""Multi-view BEV encoder, Eq. 1: F_BEV = Proj_BEV(Neck(Backbone({I_i}))).

Backbone = ResNet (backbone.py), Neck = FPN (neck.py), Proj_BEV = a stack of layers in which learned
BEV queries (one per cell of the grid of rctad/geometry.py) sample the camera feature maps by deformable
spatial cross-attention (the BEVFormer construction, in pure PyTorch with `F.grid_sample`): each cell
raises a pillar of reference points at `EncoderParams.bev_heights` (`model.bev_heights`), projects them through every camera's
intrinsics and cam_to_ego, adds learned offsets around each projection, weights the samples with learned
attention weights, masks points behind or outside a camera, and averages over the cameras that see it.

With `model.activation_checkpointing` (training only) the backbone + FPN and each BEV layer keep only
their inputs for backward and recompute the rest there (`torch.utils.checkpoint`, non-reentrant): less
memory per stream, one more forward of those parts per step (docs/memory.md). The recomputed forward
updates BatchNorm's moving averages a second time; the precise-BN pass after each stage
(`train.precise_bn`) replaces them anyway.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.checkpoint import checkpoint

from rctad.model.backbone import ResNet, load_torchvision_weights
from rctad.model.neck import FPN
from rctad.model.params import EncoderParams

NEAR_PLANE = 0.1  # metres: camera-frame depth below which a reference point counts as behind the camera


def reference_points_to_pixels(points_ego: torch.Tensor, intrinsics: torch.Tensor, cam_to_ego: torch.Tensor,
                               image_hw: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    """Project ego-frame points into every camera (the geometry of Eq. 1's Proj_BEV).

    points_ego (P, 3) or (B, P, 3); intrinsics (B, N, 3, 3); cam_to_ego (B, N, 4, 4) rigid.
    Returns uv (B, N, P, 2) in grid_sample's normalised coordinates (align_corners=False: pixel centre
    u maps to (2u + 1) / W - 1, so integer u is the centre of pixel column u) and valid (B, N, P) bool:
    depth > NEAR_PLANE and inside the image.
    """
    with torch.autocast(device_type=intrinsics.device.type, enabled=False):   # geometry stays in fp32
        return _project(points_ego.float(), intrinsics.float(), cam_to_ego.float(), image_hw)


def _project(points_ego, intrinsics, cam_to_ego, image_hw):
    b = intrinsics.shape[0]
    if points_ego.dim() == 2:
        points_ego = points_ego.unsqueeze(0).expand(b, -1, -1)
    rot, trans = cam_to_ego[..., :3, :3], cam_to_ego[..., :3, 3]             # (B, N, 3, 3), (B, N, 3)
    rel = points_ego[:, None, :, :] - trans[:, :, None, :]                   # (B, N, P, 3)
    cam = rel @ rot                                                          # R^T p, row form: (B, N, P, 3)
    pix = cam @ intrinsics.transpose(-1, -2)                                 # (B, N, P, 3)
    depth = pix[..., 2]
    uv = pix[..., :2] / depth.clamp(min=1e-5).unsqueeze(-1)
    h, w = image_hw
    scale = uv.new_tensor([2.0 / w, 2.0 / h])
    uv_norm = (uv + 0.5) * scale - 1.0
    valid = (depth > NEAR_PLANE) & (uv_norm.abs() <= 1.0).all(-1)
    return uv_norm, valid


def sinusoidal_embedding_2d(xy: torch.Tensor, dim: int, temperature: float = 10000.0) -> torch.Tensor:
    """xy (..., 2) in [0, 1] -> (..., dim) sine/cosine features (dim/2 per axis, as in DETR)."""
    half = dim // 2
    freqs = temperature ** (torch.arange(half // 2, device=xy.device, dtype=xy.dtype) * 2 / half)
    parts = []
    for k in range(2):
        t = xy[..., k:k + 1] * 2 * math.pi / freqs                           # (..., half/2)
        parts += [t.sin(), t.cos()]
    return torch.cat(parts, dim=-1)


def deformable_sample(values: list[torch.Tensor], locs: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Multi-level deformable attention core (Deformable DETR), pure grid_sample.

    values: per level (M, h, c, H_l, W_l); locs (M, Q, h, L, P, 2) in [-1, 1]; weights (M, Q, h, L, P).
    Returns (M, Q, h * c): sum over levels and points of weight * bilinear sample (zeros outside).
    """
    m, q, h, n_lvl, p, _ = locs.shape
    out = 0
    for lvl, value in enumerate(values):
        c = value.shape[2]
        v = value.flatten(0, 1)                                              # (M*h, c, H, W)
        grid = locs[:, :, :, lvl].permute(0, 2, 1, 3, 4).reshape(m * h, q, p, 2)
        s = F.grid_sample(v.float(), grid.float(), mode="bilinear", padding_mode="zeros",
                          align_corners=False)                               # (M*h, c, Q, P), fp32 under AMP
        w = weights[:, :, :, lvl].permute(0, 2, 1, 3).reshape(m * h, 1, q, p)
        out = out + (s * w.float()).sum(-1).view(m, h, c, q)                        # (M, h, c, Q)
    return out.permute(0, 3, 1, 2).reshape(m, q, -1)


class SpatialCrossAttention(nn.Module):
    """Deformable spatial cross-attention from BEV queries to multi-camera, multi-level features."""

    def __init__(self, dim: int, heads: int, levels: int, heights: int, points: int):
        super().__init__()
        self.heads, self.levels, self.heights, self.points = heads, levels, heights, points
        n = heads * levels * heights * points
        self.offsets = nn.Linear(dim, n * 2)
        self.attn = nn.Linear(dim, n)
        self.value_proj = nn.Linear(dim, dim)
        self.out_proj = nn.Linear(dim, dim)
        _init_offsets(self.offsets, heads, levels * heights, points)
        nn.init.zeros_(self.attn.weight)
        nn.init.zeros_(self.attn.bias)

    def forward(self, query: torch.Tensor, feats: list[torch.Tensor], ref_uv: torch.Tensor,
                valid: torch.Tensor) -> torch.Tensor:
        """query (B, Q, C) with position added; feats per level (B, N, C, H_l, W_l);
        ref_uv (B, N, Q, Z, 2); valid (B, N, Q, Z) bool -> (B, Q, C).

        Each camera only processes the queries it sees (gathered, padded to the busiest camera's
        count S), as BEVFormer does: a query is seen by one or two of the six cameras."""
        b, q, c = query.shape
        n_cam = feats[0].shape[1]
        h, lv, z, p = self.heads, self.levels, self.heights, self.points
        hits = valid.any(-1)                                                 # (B, N, Q)
        s = max(1, int(hits.sum(-1).max()))
        order = torch.argsort(hits.to(torch.int8), dim=-1, descending=True, stable=True)
        idx = order[..., :s].contiguous()                                    # (B, N, S) seen queries first
        sel = hits.gather(-1, idx)                                           # (B, N, S)
        q_sel = query.gather(1, idx.view(b, n_cam * s, 1).expand(-1, -1, c)).view(b, n_cam, s, c)
        uv = ref_uv.gather(2, idx[..., None, None].expand(-1, -1, -1, z, 2))   # (B, N, S, Z, 2)
        ok = valid.gather(2, idx[..., None].expand(-1, -1, -1, z)) & sel[..., None]  # (B, N, S, Z)
        off = self.offsets(q_sel).view(b, n_cam, s, h, lv, z, p, 2)
        aw = self.attn(q_sel).view(b, n_cam, s, h, lv * z * p).softmax(-1).view(b, n_cam, s, h, lv, z, p)
        aw = aw * ok[:, :, :, None, None, :, None].to(aw.dtype)             # no weight on unseen points
        norm = torch.stack([query.new_tensor([2.0 / f.shape[-1], 2.0 / f.shape[-2]]) for f in feats])  # (L, 2)
        locs = uv[:, :, :, None, None, :, None, :] + off * norm[:, None, None, :]  # (B, N, S, h, L, Z, P, 2)
        values = [self.value_proj(f.flatten(3).transpose(-1, -2))            # (B, N, HW, C)
                  .transpose(-1, -2).reshape(b * n_cam, h, c // h, *f.shape[-2:]) for f in feats]
        sampled = deformable_sample(values, locs.reshape(b * n_cam, s, h, lv, z * p, 2),
                                    aw.reshape(b * n_cam, s, h, lv, z * p))  # (B*N, S, C)
        sampled = sampled.reshape(b, n_cam * s, c) * sel.reshape(b, n_cam * s, 1).to(sampled.dtype)
        out = sampled.new_zeros(b, q, c).scatter_add(1, idx.view(b, n_cam * s, 1).expand(-1, -1, c), sampled)
        out = out / hits.sum(1).clamp(min=1).unsqueeze(-1).to(out.dtype)    # mean over seeing cameras
        return self.out_proj(out)


def _init_offsets(linear: nn.Linear, heads: int, groups: int, points: int) -> None:
    """Zero weights; bias spreads each head's points along its own direction (Deformable DETR init)."""
    nn.init.zeros_(linear.weight)
    angles = torch.arange(heads, dtype=torch.float32) * (2 * math.pi / heads)
    dirs = torch.stack([angles.cos(), angles.sin()], -1)
    dirs = dirs / dirs.abs().max(-1, keepdim=True).values                    # (h, 2)
    bias = dirs[:, None, None, :].repeat(1, groups, points, 1)
    bias = bias * torch.arange(1, points + 1, dtype=torch.float32)[None, None, :, None]
    with torch.no_grad():
        linear.bias.copy_(bias.flatten())


class BevEncoderLayer(nn.Module):
    """Spatial cross-attention, local BEV mixing (a depthwise 3x3 conv standing in for BEVFormer's
    BEV self-attention), FFN; post-norm residuals."""

    def __init__(self, dim: int, heads: int, levels: int, heights: int, points: int, hw: tuple[int, int]):
        super().__init__()
        self.hw = hw
        self.sca = SpatialCrossAttention(dim, heads, levels, heights, points)
        self.mix = nn.Sequential(nn.Conv2d(dim, dim, 3, padding=1, groups=dim), nn.Conv2d(dim, dim, 1))
        self.ffn = nn.Sequential(nn.Linear(dim, dim * 2), nn.ReLU(inplace=True), nn.Linear(dim * 2, dim))
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(dim), nn.LayerNorm(dim), nn.LayerNorm(dim)

    def forward(self, query, pos, feats, ref_uv, valid):
        query = self.norm1(query + self.sca(query + pos, feats, ref_uv, valid))  # (B, Q, C)
        b, q, c = query.shape
        grid = query.transpose(1, 2).reshape(b, c, *self.hw)
        query = self.norm2(query + self.mix(grid).flatten(2).transpose(1, 2))
        return self.norm3(query + self.ffn(query))


class BevEncoder(nn.Module):
    """Images of six cameras -> BEV feature map (Eq. 1).

    forward(images (B, N, 3, H, W), intrinsics (B, N, 3, 3), cam_to_ego (B, N, 4, 4)) -> (B, C, Hb, Wb),
    row i = +x ascending, column j = +y ascending (rctad/geometry.py).
    """

    def __init__(self, p: EncoderParams, num_cams: int = 6):
        super().__init__()
        grid = p.grid
        self.dim, self.hw = p.embed, tuple(grid.hw)
        self.activation_checkpointing = p.activation_checkpointing
        out_indices = (0, 1, 2, 3) if p.feature_stride == 4 else (1, 2, 3)      # finest level: stride 4 or 8
        self.backbone = ResNet(p.backbone_depth, out_indices=out_indices, frozen_bn=p.norm_eval)
        if p.pretrained:
            load_torchvision_weights(self.backbone, p.pretrained)
        self.neck = FPN(self.backbone.out_channels, p.embed, num_outs=p.fpn_levels)
        n_cells = self.hw[0] * self.hw[1]
        self.bev_queries = nn.Parameter(torch.randn(n_cells, p.embed) * 0.02)   # (Hb*Wb, C)
        self.cam_embed = nn.Parameter(torch.zeros(num_cams, p.embed))
        self.level_embed = nn.Parameter(torch.zeros(p.fpn_levels, p.embed))
        self.layers = nn.ModuleList(
            BevEncoderLayer(p.embed, p.heads, p.fpn_levels, len(p.bev_heights), p.points, self.hw)
            for _ in range(p.layers))
        centers = torch.as_tensor(grid.cell_centers(), dtype=torch.float32).view(n_cells, 2)
        heights = torch.as_tensor(p.bev_heights, dtype=torch.float32)
        ref = torch.cat([centers[:, None, :].expand(-1, len(heights), -1),
                         heights[None, :, None].expand(n_cells, -1, 1)], dim=-1)   # (Hb*Wb, Z, 3)
        self.register_buffer("ref_points", ref, persistent=False)
        unit = (centers + grid.range) / (2 * grid.range)
        self.register_buffer("bev_pos", sinusoidal_embedding_2d(unit, p.embed), persistent=False)

    def image_features(self, images: torch.Tensor) -> list[torch.Tensor]:
        """(B, N, 3, H, W) -> per FPN level (B, N, C, H_l, W_l) with camera and level embeddings."""
        b, n = images.shape[:2]
        if self._checkpointing():
            levels = checkpoint(self._image_levels, images.flatten(0, 1), use_reentrant=False)
        else:
            levels = self._image_levels(images.flatten(0, 1))
        return [f.view(b, n, *f.shape[1:]) + self.cam_embed[None, :n, :, None, None]
                + self.level_embed[k][None, None, :, None, None] for k, f in enumerate(levels)]

    def _image_levels(self, flat_images: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """(B*N, 3, H, W) -> the FPN levels (B*N, C, H_l, W_l)."""
        return tuple(self.neck(self.backbone(flat_images)))

    def _checkpointing(self) -> bool:
        return self.activation_checkpointing and self.training and torch.is_grad_enabled()

    def forward(self, images: torch.Tensor, intrinsics: torch.Tensor, cam_to_ego: torch.Tensor) -> torch.Tensor:
        return self.encode(images, intrinsics, cam_to_ego)[0]

    def encode(self, images: torch.Tensor, intrinsics: torch.Tensor, cam_to_ego: torch.Tensor):
        """-> (BEV (B, C, Hb, Wb), the FPN image features, per level (B, N, C, H_l, W_l))."""
        b, n, _, h, w = images.shape
        feats = self.image_features(images)
        z = self.ref_points.shape[1]
        uv, valid = reference_points_to_pixels(self.ref_points.flatten(0, 1), intrinsics.float(),
                                               cam_to_ego.float(), (h, w))
        uv = uv.view(b, n, -1, z, 2)                                          # (B, N, Q, Z, 2)
        valid = valid.view(b, n, -1, z)                                       # (B, N, Q, Z)
        query = self.bev_queries.unsqueeze(0).expand(b, -1, -1)              # (B, Q, C)
        pos = self.bev_pos.unsqueeze(0)
        for layer in self.layers:
            if self._checkpointing():
                query = checkpoint(layer, query, pos, feats, uv, valid, use_reentrant=False)
            else:
                query = layer(query, pos, feats, uv, valid)
        return query.transpose(1, 2).reshape(b, self.dim, *self.hw), feats
