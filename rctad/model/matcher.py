"""Hungarian matching of set predictions to ground truth (DETR protocol, scipy's linear_sum_assignment).

Detection cost = CLS_COST * focal class cost + BOX_COST * weighted L1 between box codes (positions in BEV
cells, log sizes, sin/cos yaw, velocity). Map cost = CLS_COST * focal class cost + PTS_COST * the L1
distance between normalised polylines, minimised over the equivalent point orders of each GT polyline
(both directions of an open polyline, every cyclic shift of a closed one in both directions).
"""
from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

from rctad.model.det_head import encode_boxes

CLS_COST, BOX_COST, PTS_COST = 2.0, 0.25, 5.0
CODE_WEIGHTS = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.2, 0.2)
BIG = 1e6          # cost of an invalid query (empty track slot)
CLOSED_TOL = 1e-3  # polylines whose ends lie closer than this (normalised units) are closed rings


def focal_class_cost(logits: torch.Tensor, labels: torch.Tensor, alpha: float = 0.25, gamma: float = 2.0):
    """(Q, C) logits, (N,) labels -> (Q, N) focal cost of calling query q class labels[n] (Deformable DETR)."""
    p = logits.sigmoid()
    pos = alpha * (1 - p) ** gamma * -(p + 1e-8).log()
    neg = (1 - alpha) * p ** gamma * -(1 - p + 1e-8).log()
    return (pos - neg)[:, labels]


def hungarian(cost: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(Q, N) cost -> (query indices, target indices), each (min(Q, N),) long."""
    if cost.numel() == 0:
        empty = torch.zeros(0, dtype=torch.long)
        return empty, empty.clone()
    c = cost.detach().float().cpu().numpy()
    rows, cols = linear_sum_assignment(np.nan_to_num(c, nan=BIG, posinf=BIG))
    return torch.as_tensor(rows, dtype=torch.long), torch.as_tensor(cols, dtype=torch.long)


@torch.no_grad()
def match_detections(logits, boxes, valid, gt_boxes, gt_labels, cell_size):
    """logits (Q, 10), boxes (Q, 9), valid (Q,) bool, gt_boxes (N, 9), gt_labels (N,) -> (q_idx, t_idx)."""
    if gt_boxes.shape[0] == 0:
        return hungarian(logits.new_zeros(logits.shape[0], 0))
    w = logits.new_tensor(CODE_WEIGHTS)
    zero = logits.new_zeros(2)
    pred = encode_boxes(boxes.float(), zero, cell_size) * w                 # (Q, 10)
    gt = encode_boxes(gt_boxes.float(), zero, cell_size) * w                # (N, 10)
    cost = CLS_COST * focal_class_cost(logits.float(), gt_labels) + BOX_COST * torch.cdist(pred, gt, p=1)
    cost = cost.masked_fill(~valid.unsqueeze(1), BIG)
    return hungarian(cost)


def polyline_orders(points: torch.Tensor) -> torch.Tensor:
    """(N, P, 2) GT polylines -> (N, S, P, 2) all equivalent point orders, S = 2 * (P - 1).

    Open polyline: itself and reversed (repeated to fill S). Closed ring (first point == last point):
    each of the P - 1 cyclic shifts of its distinct points, in both directions, closed again."""
    n, p, _ = points.shape
    s = 2 * (p - 1)
    if n == 0:
        return points.new_zeros(0, max(1, s), p, 2)
    out = []
    for line in points:
        if (line[0] - line[-1]).abs().max() < CLOSED_TOL:
            ring = line[:-1]
            shifts = [torch.roll(ring, -k, dims=0) for k in range(p - 1)]
            orders = shifts + [r.flip(0) for r in shifts]
            out.append(torch.stack([torch.cat([r, r[:1]], 0) for r in orders]))
        else:
            pair = torch.stack([line, line.flip(0)])
            out.append(pair.repeat(s // 2, 1, 1))
    return torch.stack(out)


def polyline_l1(pred: torch.Tensor, orders: torch.Tensor) -> torch.Tensor:
    """pred (M, P, 2), orders (N, S, P, 2) -> (M, N, S) mean absolute point distance."""
    return (pred[:, None, None] - orders[None]).abs().mean(dim=(-1, -2))


@torch.no_grad()
def match_polylines(logits, points_norm, gt_labels, gt_orders):
    """logits (M, 3), points_norm (M, P, 2), gt_labels (N,), gt_orders (N, S, P, 2) normalised
    -> (q_idx, t_idx, order_idx): the matched pairs and the best point order of each."""
    if gt_orders.shape[0] == 0:
        q, t = hungarian(logits.new_zeros(logits.shape[0], 0))
        return q, t, t.clone()
    dist = polyline_l1(points_norm.float(), gt_orders.float())              # (M, N, S)
    best, order = dist.min(-1)
    cost = CLS_COST * focal_class_cost(logits.float(), gt_labels) + PTS_COST * best
    q, t = hungarian(cost)
    return q, t, order[q, t].cpu()
