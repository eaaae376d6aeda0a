"""Instance memory for tracking by query propagation (one `InstanceMemory` per scene-stream slot).

Per frame (paper Section III-D, Motion-for-Detection: the previous frame's instances guide this frame's
queries through Eq. 13):
    mem.propagate(delta_pose, dt)         # boxes move by their velocity, then into the current ego frame;
                                          # scores decay by `model.track_score_decay`
    embeds, boxes = mem.motion_queries()  # (K, C), (K, 9): fed to DetSegHead as track queries (row k)
    ids = mem.update(boxes, scores, feats, track_slot)  # track_slot[q] = k if query q came from row k
A track query keeps its id while its score stays above the deletion threshold
(DELETE_FRACTION * `model.track_new_threshold`); a detection query above `model.track_new_threshold`
that no live track already covers (centre distance, DUPLICATE_DISTANCE) gets a fresh id. Ids are never
reused within a memory, also across `reset()`. A plain object holding detached tensors: no module state,
so parallel streams never share it.
"""
from __future__ import annotations

import math

import numpy as np
import torch

from rctad.model.params import TrackParams

DELETE_FRACTION = 0.5      # tracks whose score falls below this fraction of the new-track threshold end
DUPLICATE_DISTANCE = 1.0   # metres: minimum; a new detection nearer than max(this, half the track's
                           # longer side) to a kept track centre is the same object


class InstanceMemory:
    def __init__(self, p: TrackParams, embed_dim: int | None = None):
        self.capacity = p.max_instances
        self.decay = p.score_decay
        self.new_threshold = p.new_threshold
        self.delete_threshold = DELETE_FRACTION * p.new_threshold
        self.dim = embed_dim or p.embed
        self.next_id = 0
        self.reset()

    def reset(self) -> None:
        """Forget every instance (scene boundary). Ids keep counting up."""
        self.ids = torch.zeros(0, dtype=torch.long)
        self.boxes = torch.zeros(0, 9)
        self.scores = torch.zeros(0)
        self.labels = torch.zeros(0, dtype=torch.long)
        self.embeds = torch.zeros(0, self.dim)
        self.age = torch.zeros(0, dtype=torch.long)       # frames since the instance was last confirmed

    def __len__(self) -> int:
        return int(self.ids.numel())

    def propagate(self, delta_pose, dt: float) -> None:
        """Constant-velocity motion over dt seconds, then the ego motion delta_pose (4x4, previous ego
        frame -> current ego frame) applied to centres, yaw and velocities; scores decay."""
        if len(self) == 0:
            return
        t = torch.as_tensor(np.asarray(delta_pose, dtype=np.float64) if not torch.is_tensor(delta_pose)
                            else delta_pose.detach().cpu().double(), dtype=torch.float64)
        boxes = self.boxes.double().clone()
        boxes[:, 0:2] += boxes[:, 7:9] * dt
        rot, trans = t[:3, :3], t[:3, 3]
        boxes[:, 0:3] = boxes[:, 0:3] @ rot.T + trans
        dyaw = math.atan2(float(rot[1, 0]), float(rot[0, 0]))
        boxes[:, 6] = torch.remainder(boxes[:, 6] + dyaw + math.pi, 2 * math.pi) - math.pi
        boxes[:, 7:9] = boxes[:, 7:9] @ rot[:2, :2].T
        self.boxes = boxes.to(self.boxes.dtype)
        self.scores = self.scores * self.decay
        self.age = self.age + 1

    def motion_queries(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(embeds (K, C), boxes (K, 9)) of the live instances, in row order k = 0..K-1."""
        return self.embeds.clone(), self.boxes.clone()

    @torch.no_grad()
    def update(self, det_boxes: torch.Tensor, scores: torch.Tensor, query_feats: torch.Tensor,
               matched: torch.Tensor, labels: torch.Tensor | None = None) -> torch.Tensor:
        """det_boxes (Q, 9), scores (Q,), query_feats (Q, C), matched (Q,) long: the row of
        `motion_queries()` each query came from (-1: a detection query) -> ids (Q,) long (-1: no track)."""
        det_boxes, scores = det_boxes.detach().cpu().float(), scores.detach().cpu().float()
        feats, matched = query_feats.detach().cpu().float(), matched.detach().cpu().long()
        labels = torch.zeros_like(matched) if labels is None else labels.detach().cpu().long()
        ids = torch.full_like(matched, -1)
        keep = torch.zeros(len(self), dtype=torch.bool)
        for q in torch.nonzero(matched >= 0).flatten().tolist():
            k = int(matched[q])
            if k >= len(self) or scores[q] < self.delete_threshold:
                continue
            self.boxes[k], self.scores[k], self.embeds[k] = det_boxes[q], scores[q], feats[q]
            self.labels[k], self.age[k], keep[k] = labels[q], 0, True
            ids[q] = self.ids[k]
        keep |= self.scores >= self.delete_threshold                         # unconfirmed but not yet dead
        self._select(keep)
        self._add_new(det_boxes, scores, feats, labels, matched, ids)
        return ids

    def _select(self, keep: torch.Tensor) -> None:
        self.ids, self.boxes, self.scores = self.ids[keep], self.boxes[keep], self.scores[keep]
        self.labels, self.embeds, self.age = self.labels[keep], self.embeds[keep], self.age[keep]

    def _add_new(self, boxes, scores, feats, labels, matched, ids) -> None:
        cand = torch.nonzero((matched < 0) & (scores >= self.new_threshold)).flatten()
        cand = cand[scores[cand].argsort(descending=True)]
        for q in cand.tolist():
            if self._covered(boxes[q]):
                continue
            if len(self) >= self.capacity:
                worst = int(self.scores.argmin())
                if self.scores[worst] >= scores[q]:
                    continue
                self._select(torch.arange(len(self)) != worst)
            ids[q] = self.next_id
            self.next_id += 1
            self.ids = torch.cat([self.ids, ids[q:q + 1]])
            self.boxes = torch.cat([self.boxes, boxes[q:q + 1]])
            self.scores = torch.cat([self.scores, scores[q:q + 1]])
            self.labels = torch.cat([self.labels, labels[q:q + 1]])
            self.embeds = torch.cat([self.embeds, feats[q:q + 1]])
            self.age = torch.cat([self.age, torch.zeros(1, dtype=torch.long)])

    def _covered(self, box: torch.Tensor) -> bool:
        if len(self) == 0:
            return False
        dist = (self.boxes[:, :2] - box[:2]).norm(dim=1)
        radius = torch.clamp(0.5 * self.boxes[:, 3:5].max(dim=1).values, min=DUPLICATE_DISTANCE)
        return bool((dist < radius).any())


def stack_motion_queries(memories: list[InstanceMemory], capacity: int, dim: int, device=None):
    """Pad the motion queries of B memories into batch tensors for DetSegHead:
    -> embeds (B, capacity, C), boxes (B, capacity, 9), mask (B, capacity) bool."""
    b = len(memories)
    embeds, boxes = torch.zeros(b, capacity, dim), torch.zeros(b, capacity, 9)
    mask = torch.zeros(b, capacity, dtype=torch.bool)
    for i, mem in enumerate(memories):
        e, x = mem.motion_queries()
        k = min(capacity, e.shape[0])
        embeds[i, :k], boxes[i, :k], mask[i, :k] = e[:k], x[:k], True
    return embeds.to(device), boxes.to(device), mask.to(device)
