"""The sample loop every planning protocol runs: scene order, the GT ego future in the lidar frame,
and the prediction (if any) moved into that frame."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator, Mapping

import numpy as np

from rctad.evaluation.protocols.common import STEPS, plan_in_lidar
from rctad.evaluation.protocols.scene import ProtocolSample, ProtocolScene, ego_future_in_lidar


@dataclass
class PlanEntry:
    """One planning.jsonl row: the plan and the frame it is written in ("ego" or "lidar")."""

    plan: np.ndarray            # (T >= 6, 2)
    frame: str = "ego"


@dataclass
class SampleView:
    scene: ProtocolScene
    index: int                  # position of the sample in its scene
    sample: ProtocolSample
    gt: np.ndarray              # (6, 2) future lidar origins, current lidar frame
    gt_mask: np.ndarray         # (6,) bool
    plan: np.ndarray | None     # (6, 2) in the current lidar frame, None without a prediction


def samples(scenes: Mapping[str, ProtocolScene], plans: Mapping[str, PlanEntry]) -> Iterator[SampleView]:
    for scene in scenes.values():
        for k, s in enumerate(scene.samples):
            gt, mask = ego_future_in_lidar(scene, k, STEPS)
            entry = plans.get(s.token)
            plan = None if entry is None else plan_in_lidar(entry.plan[:STEPS], entry.frame, s.lidar_to_ego)
            yield SampleView(scene, k, s, gt, mask, plan)


def score_complete_samples(scenes: Mapping[str, ProtocolScene], plans: Mapping[str, PlanEntry], collides):
    """The VAD / SparseDrive sample rule: only samples whose GT future is complete are scored; each gives
    its L2 row and its collision row, a step counting where the plan collides and the GT does not.
    `collides(view, trajectory) -> (T,) bool`. Returns (l2 rows, collision rows, skipped, missing)."""
    from rctad.evaluation.protocols.common import l2_masked
    l2s, cols, skipped, missing = [], [], 0, 0
    for v in samples(scenes, plans):
        if not v.gt_mask.all():
            skipped += 1
            continue
        if v.plan is None:
            missing += 1
            continue
        l2s.append(l2_masked(v.plan, v.gt, v.gt_mask))
        cols.append(collides(v, v.plan) & ~collides(v, v.gt))
    return l2s, cols, skipped, missing
