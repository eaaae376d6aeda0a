"""Perception losses: the L_det, L_seg and L_map terms of Eq. 15, each weighted from LossParams.weights (`[loss]`).

Detection terms learn from the boxes of `det_targets.trainable_boxes` (inside the BEV square, seen by
at least one lidar or radar point); segmentation and map targets are the rasterised/vector GT as is.
- det: per decoder layer (deep supervision, averaged over layers) Hungarian matching (matcher.py), then a
  sigmoid focal class loss over all valid queries and a weighted L1 on the matched box codes (velocity
  only where `vel_valid`), normalised by the number of GT boxes.
- det_heatmap: CenterNet penalty-reduced focal loss on Gaussian class heatmaps around GT centres, plus
  L1 on the dense box code at each GT centre cell (the auxiliary dense branch that seeds the queries).
- seg: per-class BCE (positive cells weighted by `loss.seg_pos_weight`, 1 by default) + soft dice on the
  Eq. 14 output, the dice per sample (mean over valid slots).
- map: Hungarian matching with permutation-invariant polyline L1 (normalised coordinates), focal class loss.
Padded batch slots (`valid` False) contribute nothing. Every count normaliser (GT boxes, heatmap peaks,
centre cells, valid slots, polylines) is the global one of `loss_norm.global_count`, so that DDP over
ranks gives the gradients of one process on the global batch.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from rctad.model.det_head import NUM_CLASSES, encode_boxes
from rctad.model.det_targets import trainable_boxes
from rctad.model.loss_norm import global_count
from rctad.model.matcher import (BOX_COST, CLS_COST, CODE_WEIGHTS, PTS_COST, match_detections, match_polylines,
                                 polyline_orders)
from rctad.model.params import LossParams

HEAT_MIN_RADIUS = 1  # cells


def sigmoid_focal(logits: torch.Tensor, target: torch.Tensor, alpha: float = 0.25, gamma: float = 2.0):
    """Elementwise sigmoid focal loss (RetinaNet), summed; in fp32 whatever the autocast dtype (in bf16,
    1 - p_t of a confident query rounds to 0 or to steps of 1/128)."""
    logits, target = logits.float(), target.float()
    p = logits.sigmoid()
    ce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    p_t = p * target + (1 - p) * (1 - target)
    a_t = alpha * target + (1 - alpha) * (1 - target)
    return (a_t * (1 - p_t) ** gamma * ce).sum()


def _cell_size(p: LossParams, device) -> torch.Tensor:
    return torch.tensor(list(p.cell_size), device=device)


def detection_loss(out: dict, targets: list[dict], valid: torch.Tensor, p: LossParams) -> dict:
    cell = _cell_size(p, out["det_logits"].device)
    w = torch.tensor(CODE_WEIGHTS, device=out["det_logits"].device)                  # fp32 under autocast too
    n_gt = global_count(sum(int(t["labels"].numel()) for t, v in zip(targets, valid) if v), w.device)
    layers = out["det_logits_layers"].shape[0]
    cls_total, box_total = 0.0, 0.0
    for lvl in range(layers):
        logits, boxes = out["det_logits_layers"][lvl], out["det_boxes_layers"][lvl]
        codes, refs = out["det_codes_layers"][lvl], out["det_refs_layers"][lvl]
        for b, t in enumerate(targets):
            if not valid[b]:
                continue
            gt_boxes, gt_labels = t["boxes"].to(boxes.device).float(), t["labels"].to(boxes.device).long()  # GT stays fp32
            q, g = match_detections(logits[b], boxes[b], out["query_valid"][b], gt_boxes, gt_labels, cell)
            q, g = q.to(boxes.device), g.to(boxes.device)
            target = torch.zeros_like(logits[b])
            target[q, gt_labels[g]] = 1.0
            vq = out["query_valid"][b]
            cls_total = cls_total + sigmoid_focal(logits[b][vq], target[vq])
            if q.numel():
                gt_code = encode_boxes(gt_boxes[g], refs[b][q], cell)
                mask = torch.ones_like(gt_code)
                vel = t.get("vel_valid")
                if vel is not None:
                    mask[:, 8:10] = vel.to(boxes.device)[g].to(mask.dtype).unsqueeze(-1)
                box_total = box_total + ((codes[b][q].float() - gt_code).abs() * w * mask).sum()
    cls_loss = CLS_COST * cls_total / (n_gt * layers)
    box_loss = BOX_COST * box_total / (n_gt * layers)
    zero = out["det_logits"].sum() * 0.0
    return {"det_cls": cls_loss + zero, "det_box": box_loss + zero}


def draw_gaussian(plane: torch.Tensor, row: float, col: float, radius: float, rows: torch.Tensor,
                  cols: torch.Tensor) -> None:
    """CenterNet peak, in place: plane (H, W) = max(plane, exp(-d^2 / 2 sigma^2)) around (row, col), with
    r = max(HEAT_MIN_RADIUS, round(radius)) cells and sigma = (2r + 1) / 6; rows (H, 1), cols (1, W)."""
    sigma = (2 * max(HEAT_MIN_RADIUS, round(radius)) + 1) / 6.0
    g = torch.exp(-((rows - row) ** 2 + (cols - col) ** 2) / (2 * sigma ** 2))
    torch.maximum(plane, g, out=plane)


def heatmap_targets(targets: list[dict], p: LossParams, device) -> tuple[torch.Tensor, list[tuple[torch.Tensor, ...]]]:
    """Gaussian class heatmaps (B, 10, Hb, Wb) and per sample (flat cell idx, box index) of each centre.

    Radius in cells: max(HEAT_MIN_RADIUS, round(half the box diagonal / cell size)), sigma = (2r + 1) / 6.
    """
    hb, wb = p.grid.hw
    rng = p.grid.range
    cell = _cell_size(p, device)
    heat = torch.zeros(len(targets), NUM_CLASSES, hb, wb, device=device)
    rows = torch.arange(hb, device=device, dtype=torch.float32)[:, None]
    cols = torch.arange(wb, device=device, dtype=torch.float32)[None, :]
    centres = []
    cell_min = float(cell.min())
    for b, t in enumerate(targets):
        boxes = t["boxes"].to(device).float()
        rc = (boxes[:, :2] + rng) / cell                                     # fractional (row, col)
        inside = (rc[:, 0] >= 0) & (rc[:, 0] < hb) & (rc[:, 1] >= 0) & (rc[:, 1] < wb)
        idx = torch.nonzero(inside).flatten()
        cell_rc = rc[idx].floor().long()
        # one host copy per sample, not one per box and value (each is a device sync on a GPU)
        sizes, labels = boxes[idx, 3:5].tolist(), t["labels"][idx.to(t["labels"].device)].tolist()
        for (i, j), (w, l), lab in zip(cell_rc.tolist(), sizes, labels):
            diag = 0.5 * math.hypot(w, l) / cell_min
            draw_gaussian(heat[b, int(lab)], i, j, diag, rows, cols)
        centres.append((cell_rc[:, 0] * wb + cell_rc[:, 1], idx))
    return heat, centres


def heatmap_focal(logits: torch.Tensor, gt: torch.Tensor, alpha: float = 2.0, beta: float = 4.0) -> torch.Tensor:
    """CenterNet penalty-reduced focal loss, normalised by the global number of peaks (cells with gt == 1).
    In fp32 whatever the autocast dtype: in bf16 / fp16, 1 - 1e-4 rounds to 1 and log(1 - p) to -inf."""
    p = logits.float().sigmoid().clamp(1e-4, 1 - 1e-4)
    gt = gt.float()
    pos = gt.eq(1).to(p.dtype)
    pos_loss = -(p.log() * (1 - p) ** alpha * pos).sum()
    neg_loss = -((1 - p).log() * p ** alpha * (1 - gt) ** beta * (1 - pos)).sum()
    return (pos_loss + neg_loss) / global_count(pos.sum())


def dense_box_loss(dense: torch.Tensor, targets: list[dict], centres, valid, p: LossParams) -> torch.Tensor:
    """L1 between the dense box code (B, 10, Hb, Wb) at each GT centre cell and the GT code, normalised
    by the global number of centre cells."""
    b_, _, hb, wb = dense.shape
    cell = _cell_size(p, dense.device)
    w = torch.tensor(CODE_WEIGHTS, device=dense.device)                              # fp32 under autocast too
    flat = dense.flatten(2).transpose(1, 2)                                  # (B, HbWb, 10)
    total, count = dense.sum() * 0.0, 0
    for b, (t, (cells, idx)) in enumerate(zip(targets, centres)):
        if not valid[b] or idx.numel() == 0:
            continue
        boxes = t["boxes"].to(dense.device).float()[idx]                     # GT in fp32, never the prediction dtype
        rows, cols = cells // wb, cells % wb
        ref = (torch.stack([rows, cols], -1).float() + 0.5) * cell - p.grid.range
        gt = encode_boxes(boxes, ref, cell)
        mask = torch.ones_like(gt)
        if t.get("vel_valid") is not None:
            mask[:, 8:10] = t["vel_valid"].to(dense.device)[idx].to(mask.dtype).unsqueeze(-1)
        total = total + ((flat[b, cells].float() - gt).abs() * w * mask).sum()
        count += idx.numel()
    return total / global_count(count, dense.device)


def segmentation_loss(logits: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor,
                      pos_weight: tuple[float, ...] | None = None) -> torch.Tensor:
    """Per-class BCE (mean over elements; positive cells of class c weighted by pos_weight[c]) + soft
    dice (per valid slot and class, mean over classes, then over the valid slots of the global batch)
    over (B, 6, Hb, Wb), valid slots only.

    The dice is per sample, not over the batch: a dice of batch sums does not decompose over ranks.
    """
    logits, gt = logits[valid].float(), gt[valid].float()                    # (V, 6, Hb, Wb) fp32 under autocast too
    n_slots = global_count(logits.shape[0], logits.device)
    per_slot = logits[0].numel() if logits.shape[0] else 1
    pw = None if pos_weight is None else torch.tensor(pos_weight, device=logits.device).view(-1, 1, 1)  # (6, 1, 1) fp32
    bce = F.binary_cross_entropy_with_logits(logits, gt, reduction="sum", pos_weight=pw) / (n_slots * per_slot)
    p = logits.sigmoid()
    inter = (p * gt).sum(dim=(2, 3))                                         # (V, 6)
    dice = 1 - (2 * inter + 1) / (p.sum(dim=(2, 3)) + gt.sum(dim=(2, 3)) + 1)  # (V, 6)
    return bce + dice.mean(dim=1).sum() / n_slots


def map_loss(out: dict, targets: list[dict], valid: torch.Tensor, p: LossParams) -> dict:
    logits, pts = out["map_logits"], out["map_points_norm"]
    extent = torch.tensor(p.map_range_xy, device=pts.device)                        # fp32 under autocast too
    cls_total, pts_total, n_gt = logits.sum() * 0.0, pts.sum() * 0.0, 0
    for b, t in enumerate(targets):
        if not valid[b]:
            continue
        labels = t["map_labels"].to(logits.device).long()
        gt_norm = ((t["map_points"].to(pts.device).float() / extent + 1) / 2).clamp(0.0, 1.0)  # (N, P, 2) fp32
        orders = polyline_orders(gt_norm)                                    # (N, S, P, 2)
        q, g, o = match_polylines(logits[b], pts[b], labels, orders)
        q, g, o = q.to(pts.device), g.to(pts.device), o.to(pts.device)
        target = torch.zeros_like(logits[b])
        target[q, labels[g]] = 1.0
        cls_total = cls_total + sigmoid_focal(logits[b], target)
        if q.numel():
            pts_total = pts_total + (pts[b][q].float() - orders[g, o]).abs().mean(dim=(-1, -2)).sum()
        n_gt += labels.numel()
    n_gt = global_count(n_gt, logits.device)
    return {"map_cls": CLS_COST * cls_total / n_gt, "map_pts": PTS_COST * pts_total / n_gt}


def perception_loss(out: dict, targets: list[dict], seg_gt: torch.Tensor, p: LossParams,
                    valid: torch.Tensor | None = None) -> dict:
    """All perception terms. Returns unweighted parts (det_cls, det_box, heatmap, dense_box, seg_bce_dice,
    map_cls, map_pts) and the weighted Eq. 15 terms det, det_heatmap, seg, map and their sum `total`."""
    dev = out["det_logits"].device
    if valid is None:
        valid = torch.ones(len(targets), dtype=torch.bool)
    valid = valid.to(dev).bool()
    det_gt = [trainable_boxes(t, p.grid.range) for t in targets]     # in range and seen (det_targets.py)
    parts = detection_loss(out, det_gt, valid, p)
    heat_gt, centres = heatmap_targets(det_gt, p, dev)
    parts["heatmap"] = heatmap_focal(out["heatmap"][valid], heat_gt[valid])
    parts["dense_box"] = dense_box_loss(out["dense_boxes"], det_gt, centres, valid, p)
    parts["seg_bce_dice"] = segmentation_loss(out["seg_logits"], seg_gt.to(dev), valid, p.weights.seg_pos_weight)
    if "map_logits" in out:
        parts.update(map_loss(out, targets, valid, p))
    lw = p.weights
    weighted = {
        "det": lw.det * (parts["det_cls"] + parts["det_box"]),
        "det_heatmap": lw.det_heatmap * (parts["heatmap"] + parts["dense_box"]),
        "seg": lw.seg * parts["seg_bce_dice"],
    }
    if "map_cls" in parts:
        weighted["map"] = lw.map * (parts["map_cls"] + parts["map_pts"])
    weighted["total"] = sum(weighted.values())
    return {**parts, **weighted}
