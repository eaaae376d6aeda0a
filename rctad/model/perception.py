"""The perception half on its own: BEV encoder (Eq. 1) -> Detection and Segmentation Head (Eq. 13-14)
+ vector map head. The full RCTAD model composes the same three modules with RCA between the encoder and
the heads and the planner after them; this module serves perception-only tests and cost measurements."""
from __future__ import annotations

import torch
from torch import nn

from rctad.model.bev_encoder import BevEncoder
from rctad.model.det_head import DetSegHead
from rctad.model.map_head import MapHead
from rctad.model.params import ModelParams
from rctad.model.perception_loss import perception_loss
from rctad.model.perspective_head import PerspectiveHead, perspective_term


class Perception(nn.Module):
    def __init__(self, p: ModelParams):
        super().__init__()
        self.loss_params = p.loss
        self.encoder = BevEncoder(p.encoder)
        self.det_seg = DetSegHead(p.det)
        self.map_head = MapHead(p.map)
        self.perspective = PerspectiveHead(p.embed) if p.loss.weights.det_2d > 0 else None

    def forward(self, batch: dict, track_queries=None, track_mask=None, track_boxes=None) -> dict:
        """batch in the docs/interfaces.md format (images, intrinsics, cam_to_ego used) -> dict with
        bev (B, C, Hb, Wb) and the outputs of DetSegHead and MapHead."""
        bev, feats = self.encoder.encode(batch["images"], batch["intrinsics"], batch["cam_to_ego"])  # (B, C, Hb, Wb)
        out = {"bev": bev}
        if self.perspective is not None and self.training:
            out["heatmap_2d"] = self.perspective(feats[0])                             # (B, N, 10, h, w)
        out.update(self.det_seg(bev, track_queries, track_mask, track_boxes))
        out.update(self.map_head(bev))
        return out

    def loss(self, out: dict, batch: dict) -> dict:
        valid = batch.get("valid")
        if valid is None:
            valid = torch.ones(len(batch["targets"]), dtype=torch.bool)
        losses = perception_loss(out, batch["targets"], batch["seg"], self.loss_params, valid=valid)
        if "heatmap_2d" in out:
            losses["det_2d"] = perspective_term(out, batch, self.loss_params, valid)
            losses["total"] = losses["total"] + losses["det_2d"]
        return losses
