"""StreamState: all temporal state of the model, one `SlotState` per parallel scene stream.

A slot holds RCA's short-term buffer and long-term bank (with the Eq. 6 instance embeddings), the
tracker's InstanceMemory, the planner's Eq. 9 sequences, the previous final BEV (L_mem) and the previous
ego pose. Everything stored is detached; modules keep no per-stream attributes, so two streams in one
batch never share state and a slot is reset at its scene boundary (`batch["is_first"]`).
"""
from __future__ import annotations

import collections
from dataclasses import dataclass, field, fields, is_dataclass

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


HOST_FIELDS = frozenset({"pose", "prev_pose"})   # ego-to-global poses: float64 on the host (rctad.py)


def move_state(obj, device: torch.device | str):
    """`obj` (a StreamState, a slot, or any part of one) with its tensors where a fresh run on `device`
    keeps them: everything on `device` except what the model keeps on the host, namely the tracker's
    InstanceMemory (it works on CPU tensors, tracker.py) and ego poses (HOST_FIELDS). Used on resume,
    since a checkpoint is loaded onto the CPU. Moves in place and returns `obj`."""
    device = torch.device(device)
    return _move(obj, device, host=False)


def _move(obj, device: torch.device, host: bool):
    if torch.is_tensor(obj):
        return obj.to("cpu" if host else device)
    if isinstance(obj, InstanceMemory):
        host = True
    if isinstance(obj, list):
        return [_move(v, device, host) for v in obj]
    if isinstance(obj, tuple):
        return tuple(_move(v, device, host) for v in obj)
    if isinstance(obj, collections.deque):
        return collections.deque((_move(v, device, host) for v in obj), maxlen=obj.maxlen)
    if isinstance(obj, dict):
        return {k: _move(v, device, host) for k, v in obj.items()}
    names = [f.name for f in fields(obj)] if is_dataclass(obj) else list(getattr(obj, "__dict__", {}))
    for name in names:
        object.__setattr__(obj, name, _move(getattr(obj, name), device, host or name in HOST_FIELDS))
    return obj
