"""Which GT boxes a detection loss may learn from.

A box is a training target when its centre lies inside the BEV square (|x|, |y| < bev_range; mmdet3d's
ObjectRangeFilter) and it holds at least one lidar or radar point (the nuScenes "valid flag" of the
BEVFormer / UniAD data infos, the same num_pts > 0 rule the devkit's DetectionEval applies to GT).
Without this filter the Hungarian matcher must assign a query to every box of the sample: on the
synthetic set 62% of the annotated boxes lie outside the 51.2 m square and another 11% are hidden,
so most matched queries were pulled towards targets they cannot see or reach.
"""
from __future__ import annotations

import torch


def trainable_box_index(target: dict, bev_range: float) -> torch.Tensor:
    """(K,) long indices into target["boxes"] of the boxes a detection loss learns from."""
    boxes = target["boxes"]                                                  # (N, 9)
    inside = (boxes[:, 0].abs() < bev_range) & (boxes[:, 1].abs() < bev_range)
    pts = target.get("num_pts")
    seen = pts.to(boxes.device) > 0 if pts is not None else torch.ones_like(inside)
    return torch.nonzero(inside & seen).flatten()


def trainable_boxes(target: dict, bev_range: float) -> dict:
    """boxes (K, 9), labels (K,), vel_valid (K,) | None, index (K,) of the trainable boxes of one sample."""
    idx = trainable_box_index(target, bev_range)
    vel = target.get("vel_valid")
    return {"boxes": target["boxes"][idx], "labels": target["labels"][idx],
            "vel_valid": vel[idx] if vel is not None else None, "index": idx}
