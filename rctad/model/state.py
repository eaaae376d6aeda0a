"""StreamState: all temporal state of the model, one `SlotState` per parallel scene stream.

A slot holds RCA's short-term buffer and long-term bank (with the Eq. 6 instance embeddings), the
tracker's InstanceMemory, the planner's Eq. 9 sequences, the previous final BEV (L_mem) and the previous
ego pose. Everything stored is detached; modules keep no per-stream attributes, so two streams in one
batch never share state and a slot is reset at its scene boundary (`batch["is_first"]`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import torch

from rctad.model.params import RCAParams, TrackParams
from rctad.model.planner.planner import PlannerSlot
from rctad.model.rca.module import RcaSlot
from rctad.model.tracker import InstanceMemory


@dataclass
class SlotState:
    rca: RcaSlot
    tracker: InstanceMemory
    planner: PlannerSlot = field(default_factory=PlannerSlot)
    prev_final: torch.Tensor | None = None    # (C, H, W) final BEV of the previous frame
    prev_pose: torch.Tensor | None = None     # (4, 4) float64 ego-to-global of the previous frame
    prev_reliable: bool = False               # previous frame's R >= tau (or RCA off)
    prev_timestamp: float | None = None       # microseconds, when the batch carries timestamps
    frames: int = 0                           # frames seen since the last reset

    @staticmethod
    def create(rca: RCAParams, track: TrackParams) -> "SlotState":
        return SlotState(RcaSlot.create(rca), InstanceMemory(track))

    def reset(self) -> None:
        self.rca.reset()
        self.tracker.reset()
        self.planner.reset()
        self.prev_final = self.prev_pose = self.prev_timestamp = None
        self.prev_reliable, self.frames = False, 0

    def detach_(self) -> None:
        self.rca.detach_()
        if self.prev_final is not None:
            self.prev_final = self.prev_final.detach()


@dataclass
class StreamState:
    slots: list[SlotState]

    def __len__(self) -> int:
        return len(self.slots)

    def reset_slot(self, b: int) -> None:
        self.slots[b].reset()

    def detach_(self) -> "StreamState":
        for s in self.slots:
            s.detach_()
        return self


def init_state(rca: RCAParams, track: TrackParams, batch_size: int) -> StreamState:
    """A fresh state for `batch_size` scene streams (RCTAD.init_state passes the model's own params)."""
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    return StreamState([SlotState.create(rca, track) for _ in range(batch_size)])
