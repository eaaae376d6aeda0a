"""Scene streams: which record each of the B batch slots plays at each step of an epoch.

Each epoch the scenes are shuffled with a generator seeded by (seed, epoch); rank r of a world of w
takes scenes r, r + w, r + 2w, ... of that order (DDP sharding: every scene goes to one rank), and
its scenes go to its B slots round-robin. A slot plays its scenes whole and in time order; once it
runs out it is padded (`-1`, `valid=False` in the batch). Every rank runs the same number of steps
per epoch (the longest slot of any rank), so collective ops in DDP never wait on a finished rank.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rctad.data.records import SampleRecord

PAD = -1


def scene_groups(records: list[SampleRecord]) -> list[list[int]]:
    """Record indices grouped per scene, in record order (records are scene-ordered)."""
    groups: list[list[int]] = []
    last = None
    for i, r in enumerate(records):
        if r.scene_token != last:
            groups.append([])
            last = r.scene_token
        groups[-1].append(i)
    return groups


@dataclass(frozen=True)
class StreamPlan:
    """The record index per (slot, step) of one epoch on one rank; PAD where a slot has run out."""

    slots: tuple[tuple[int, ...], ...]   # (B,) tuples of record indices in play order
    steps: int                           # steps in this epoch (same on every rank)

    def at(self, slot: int, step: int) -> int:
        s = self.slots[slot]
        return s[step] if step < len(s) else PAD


def _rank_slots(groups: list[list[int]], order: list[int], batch_size: int, rank: int, world: int):
    slots: list[list[int]] = [[] for _ in range(batch_size)]
    for j, g in enumerate(order[rank::world]):
        slots[j % batch_size] += groups[g]
    return slots


def plan_epoch(groups: list[list[int]], batch_size: int, epoch: int, *, seed: int = 0, shuffle: bool = True,
               rank: int = 0, world: int = 1) -> StreamPlan:
    """The plan of one epoch for one rank (module docstring)."""
    order = list(range(len(groups)))
    if shuffle:
        np.random.default_rng([int(seed), int(epoch)]).shuffle(order)
    per_rank = [_rank_slots(groups, order, batch_size, r, world) for r in range(world)]
    steps = max((len(s) for slots in per_rank for s in slots), default=0)
    return StreamPlan(slots=tuple(tuple(s) for s in per_rank[rank]), steps=steps)


def spread_subset(records: list[SampleRecord], frames: int, *, min_run: int = 8) -> list[SampleRecord]:
    """About `frames` records spread over the split: the first key frames of evenly spaced scenes.

    Each chosen scene contributes a run from its start (at least `min_run` frames where the scene has
    them), so temporal state warms up as in evaluation; the scenes are spaced evenly through the split
    so the subset does not describe the first scene alone. `frames <= 0` or a split no larger than
    `frames` gives every record.
    """
    if frames <= 0 or len(records) <= frames:
        return list(records)
    groups = scene_groups(records)
    n_scenes = max(1, min(len(groups), -(-frames // min_run)))
    chosen = np.linspace(0, len(groups) - 1, n_scenes).round().astype(int)
    per_scene = -(-frames // n_scenes)
    return [records[i] for g in dict.fromkeys(chosen.tolist()) for i in groups[g][:per_scene]]
