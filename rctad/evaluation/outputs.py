"""Model outputs (docs/interfaces.md §2) -> per-sample prediction records (§3), in the ego frame.

One `SamplePrediction` per evaluated key frame; the writers in `predictions.py` turn a list of them
into the files `rctad score` reads. Decoding rules:
- detection: sigmoid class scores, the best class per query, the top `max_boxes` queries by score
  (devkit protocol: up to 300 per sample for detection, no score threshold), after a class-wise
  circle NMS where `decode.det_nms_radii` asks for one (not in the paper; rctad/evaluation/nms.py);
- tracking: the same boxes with the instance id the model's instance memory carries (-1: none);
- motion: each detected agent's 6 modes, offsets added to the box centre (absolute ego positions);
- planning: the plan of the sample's command, plus the three per-command plans;
- segmentation: sigmoid > 0.5 per class (or `decode.seg_thresholds`); mapping: softmax-free sigmoid scores, best class.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from rctad.evaluation.decode import DecodeSettings
from rctad.evaluation.nms import circle_nms
from rctad.evaluation.seg_threshold import threshold_masks


@dataclass
class SamplePrediction:
    sample_token: str
    scene_name: str
    frame_index: int
    boxes: np.ndarray            # (N, 9) x, y, z, w, l, h, yaw, vx, vy (ego frame)
    scores: np.ndarray           # (N,)
    labels: np.ndarray           # (N,) DETECTION_CLASSES index
    track_ids: np.ndarray        # (N,) int, -1 where the memory gave none
    motion: np.ndarray | None    # (N, modes, 12, 2) absolute ego positions
    motion_scores: np.ndarray | None  # (N, modes)
    command: int
    plan: np.ndarray | None      # (6, 2) for the command
    plans_per_command: np.ndarray | None  # (3, 6, 2)
    seg: np.ndarray | None       # (6, Hb, Wb) uint8
    map_labels: np.ndarray | None    # (M,)
    map_scores: np.ndarray | None    # (M,)
    map_points: np.ndarray | None    # (M, 20, 2)
    reliability: dict = field(default_factory=dict)
    corrupted: list[bool] = field(default_factory=list)


def _np(x: torch.Tensor) -> np.ndarray:
    return x.detach().float().cpu().numpy()


def decode_sample(out: dict, batch: dict, b: int, frame_index: int, decode: DecodeSettings = DecodeSettings(),
                  max_boxes: int = 300) -> SamplePrediction:
    """Predictions of batch slot b under `decode` (rctad/evaluation/decode.py): its `det_nms_radii`, the
    class-wise circle NMS before the `max_boxes` cap (rctad/evaluation/nms.py), none when empty; its
    `seg_thresholds`, the BEV masks' cuts (rctad/evaluation/seg_threshold.py), 0.5 when empty."""
    boxes, scores, labels, track_ids, motion, motion_scores = _detections(out, b, max_boxes, decode.det_nms_radii)
    plan, plans = _plans(out, batch, b)
    return SamplePrediction(
        sample_token=batch["sample_token"][b], scene_name=batch["scene_name"][b], frame_index=frame_index,
        boxes=boxes, scores=scores, labels=labels, track_ids=track_ids,
        motion=motion, motion_scores=motion_scores,
        command=int(batch["command"][b]), plan=plan, plans_per_command=plans,
        seg=threshold_masks(_np(out["seg_logits"][b].sigmoid()), decode.seg_thresholds)
        if out.get("seg_logits") is not None else None,
        **_map(out, b),
        reliability=dict(out["reliability"][b]) if out.get("reliability") else {},
        corrupted=[bool(c) for c in batch["corrupted"][b].tolist()] if "corrupted" in batch else [],
    )


def _detections(out: dict, b: int, max_boxes: int, nms_radii: tuple[float, ...] = ()):
    if out.get("det_logits") is None:
        empty = np.zeros((0,))
        return np.zeros((0, 9)), empty, empty.astype(np.int64), empty.astype(np.int64), None, None
    prob = out["det_logits"][b].sigmoid()               # (Q, 10)
    score, label = prob.max(dim=-1)                      # (Q,)
    if any(r > 0 for r in nms_radii):   # all radii 0: the plain order, as without NMS
        xy = _np(out["det_boxes"][b][:, :2]).astype(np.float64)
        kept = circle_nms(xy, _np(score).astype(np.float64), label.cpu().numpy(), nms_radii)[:max_boxes]
        order = torch.from_numpy(kept).to(score.device)
    else:
        order = torch.argsort(score, descending=True)[:max_boxes]
    boxes = _np(out["det_boxes"][b][order])
    track = out.get("track_ids")
    track_ids = track[b][order].cpu().numpy().astype(np.int64) if track is not None else np.full(len(order), -1)
    motion = motion_scores = None
    if out.get("motion") is not None:
        offsets = _np(out["motion"][b][order])           # (N, modes, 12, 2)
        motion = offsets + boxes[:, None, None, :2]
        motion_scores = _np(out["motion_scores"][b][order].softmax(-1))
    return boxes, _np(score[order]), label[order].cpu().numpy().astype(np.int64), track_ids, motion, motion_scores


def _plans(out: dict, batch: dict, b: int):
    if out.get("plan") is None:
        return None, None
    plans = _np(out["plan"][b])                          # (3, 6, 2)
    return plans[int(batch["command"][b])], plans


def _map(out: dict, b: int) -> dict:
    if out.get("map_logits") is None:
        return {"map_labels": None, "map_scores": None, "map_points": None}
    prob = out["map_logits"][b].sigmoid()                # (M, 3)
    score, label = prob.max(dim=-1)
    return {"map_labels": label.cpu().numpy().astype(np.int64), "map_scores": _np(score),
            "map_points": _np(out["map_points"][b])}
