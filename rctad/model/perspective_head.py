"""Perspective (image-plane) auxiliary supervision of the backbone: per-camera class heatmaps of
projected box centres, on the finest FPN level.

Not part of the paper's model: an auxiliary training signal in the manner of BEVFormer v2's
perspective head (and the 2D auxiliary losses of Sparse4D / SparseDrive), switched on by
`loss.det_2d > 0` (the tiny preset, which trains its backbone from scratch). It tells the image
features where objects are directly, instead of only through the BEV projection, and adds nothing at
inference: the head runs only while training.

Targets: every detection target box (det_targets.py) whose centre projects in front of a camera and
inside its image gets a Gaussian peak at its centre cell of that camera's stride-s map, radius
max(1, half the projected box diagonal in cells), sigma = (2r + 1) / 6 (CenterNet); the loss is
the CenterNet penalty-reduced focal loss over all cameras, normalised by the global number of peaks.
"""
from __future__ import annotations

import math

import torch
from torch import nn

from rctad.model.bev_encoder import reference_points_to_pixels
from rctad.model.det_head import NUM_CLASSES
from rctad.model.det_targets import trainable_boxes
from rctad.model.params import LossParams
from rctad.model.perception_loss import draw_gaussian, heatmap_focal


class PerspectiveHead(nn.Module):
    """(B, N, C, h, w) image features -> (B, N, 10, h, w) class heatmap logits."""

    def __init__(self, dim: int):
        super().__init__()
        self.net = nn.Sequential(nn.Conv2d(dim, dim, 3, padding=1), nn.ReLU(inplace=True),
                                 nn.Conv2d(dim, NUM_CLASSES, 1))
        nn.init.constant_(self.net[-1].bias, -math.log((1 - 0.1) / 0.1))

    def forward(self, feats: torch.Tensor) -> torch.Tensor:
        b, n = feats.shape[:2]
        return self.net(feats.flatten(0, 1)).unflatten(0, (b, n))


def perspective_targets(targets: list[dict], intrinsics: torch.Tensor, cam_to_ego: torch.Tensor,
                        image_hw: tuple[int, int], feat_hw: tuple[int, int], bev_range: float) -> torch.Tensor:
    """GT heatmaps (B, N, 10, h, w) of the projected centres of the detection target boxes."""
    b, n = intrinsics.shape[:2]
    h, w = feat_hw
    heat = torch.zeros(b, n, NUM_CLASSES, h, w, device=intrinsics.device)
    rows = torch.arange(h, device=heat.device, dtype=torch.float32)[:, None]
    cols = torch.arange(w, device=heat.device, dtype=torch.float32)[None, :]
    for i, t in enumerate(targets):
        gt = trainable_boxes(t, bev_range)
        if gt["labels"].numel() == 0:
            continue
        centres = gt["boxes"][:, :3].to(heat.device).float()                      # (K, 3) ego
        uv, ok = reference_points_to_pixels(centres, intrinsics[i:i + 1], cam_to_ego[i:i + 1], image_hw)
        # grid_sample (align_corners=False) coordinates -> feature cells, whose centres are integers
        cell_col = ((uv[0, ..., 0] + 1) * w / 2 - 0.5).round().clamp(0, w - 1)    # (N, K)
        cell_row = ((uv[0, ..., 1] + 1) * h / 2 - 0.5).round().clamp(0, h - 1)
        depth = (centres[None] - cam_to_ego[i, :, None, :3, 3]).norm(dim=-1)      # (N, K) metres
        diag = gt["boxes"][:, 3:5].to(heat.device).float().norm(dim=-1)          # (K,)
        radius = 0.5 * intrinsics[i, :, 0, 0, None] * diag[None] / depth * (w / image_hw[1])  # (N, K) cells
        pairs = ok[0].nonzero().tolist()
        for (c, k), r, row, col in zip(pairs, radius[ok[0]].tolist(), cell_row[ok[0]].tolist(),
                                       cell_col[ok[0]].tolist()):
            draw_gaussian(heat[i, c, int(gt["labels"][k])], row, col, r, rows, cols)
    return heat


def perspective_loss(logits: torch.Tensor, targets: list[dict], intrinsics: torch.Tensor, cam_to_ego: torch.Tensor,
                     image_hw: tuple[int, int], valid: torch.Tensor, bev_range: float) -> torch.Tensor:
    """logits (B, N, 10, h, w) of PerspectiveHead -> scalar loss over the valid slots."""
    gt = perspective_targets(targets, intrinsics.float(), cam_to_ego.float(), image_hw, tuple(logits.shape[-2:]),
                             bev_range)
    return heatmap_focal(logits[valid].flatten(0, 1).float(), gt[valid].flatten(0, 1))


def perspective_term(out: dict, batch: dict, p: LossParams, valid: torch.Tensor) -> torch.Tensor:
    """The weighted auxiliary term loss.det_2d * L_2d of a model output holding `heatmap_2d`."""
    dev = out["heatmap_2d"].device
    return p.weights.det_2d * perspective_loss(out["heatmap_2d"], batch["targets"], batch["intrinsics"].to(dev),
                                              batch["cam_to_ego"].to(dev), tuple(batch["images"].shape[-2:]),
                                              valid.to(dev).bool(), p.grid.range)
