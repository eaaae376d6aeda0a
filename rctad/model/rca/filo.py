"""The short-term Reliable Features buffer M_t of RCA (Eq. 5 and Algorithm 1, step 4).

Entries are (feature, reliability, age) tuples plus the ego pose the feature lives in (so that it
can be warped to any later frame). Rules, as the paper states them:
- Eq. 5: an entry is pushed only on the meta-update path (R_t < tau); reliable frames leave M as is.
- capacity K: when the buffer holds more than K entries, the entry with the lowest retention
  R_i * exp(-beta a_i) is evicted: among equally reliable entries that is the oldest, among
  equally old ones the least reliable ("the oldest or least-reliable entry").
- promotion: every entry whose R_i exceeds the mean reliability of the buffer is refreshed
  (age reset to 0, weight 1); every other entry keeps the decay weight w_i = exp(-beta a_i).
Features are stored detached: the buffer is state carried across frames, never a graph.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch


@dataclass
class Entry:
    feature: torch.Tensor       # (C, H, W), detached
    reliability: float          # R_i in [0, 1]
    age: int                    # frames since stored (or since last promoted)
    pose: torch.Tensor          # (4, 4) float64 ego-to-global of the frame the feature lives in
    weight: float = 1.0         # w_i = exp(-beta a_i), 1 when promoted


def decay_weight(age: int, beta: float) -> float:
    """Eq. 5 (text): w_i = exp(-beta * a_i)."""
    return math.exp(-beta * age)


class FiloBuffer:
    """Short-term buffer of one stream slot (capacity K, decay beta)."""

    def __init__(self, capacity: int, beta: float):
        if capacity < 1:
            raise ValueError(f"FILO capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self.beta = beta
        self.entries: list[Entry] = []

    def __len__(self) -> int:
        return len(self.entries)

    def reset(self) -> None:
        self.entries = []

    def push(self, feature: torch.Tensor, reliability: float, pose: torch.Tensor) -> Entry:
        """Eq. 5, case R_t < tau: M_t = Push(M_{t-1}, f~_t). Capacity is enforced by `maintain`."""
        entry = Entry(feature.detach(), float(reliability), 0, pose.detach().clone())
        self.entries.append(entry)
        return entry

    def tick(self) -> None:
        """One frame passes: every entry ages by one."""
        for e in self.entries:
            e.age += 1
            e.weight = decay_weight(e.age, self.beta)

    def retention(self, e: Entry) -> float:
        return e.reliability * decay_weight(e.age, self.beta)

    def evict(self) -> list[Entry]:
        """Algorithm 1 step 4, first half: while |M| > K drop the lowest-retention entry (ties: oldest)."""
        dropped = []
        while len(self.entries) > self.capacity:
            idx = min(range(len(self.entries)),
                      key=lambda i: (self.retention(self.entries[i]), -self.entries[i].age, i))
            dropped.append(self.entries.pop(idx))
        return dropped

    def promote_and_decay(self) -> None:
        """Algorithm 1 step 4, second half: R_i > mean(R) -> refresh (age 0); else w_i = exp(-beta a_i)."""
        if not self.entries:
            return
        mean_r = sum(e.reliability for e in self.entries) / len(self.entries)
        for e in self.entries:
            if e.reliability > mean_r:
                e.age, e.weight = 0, 1.0
            else:
                e.weight = decay_weight(e.age, self.beta)

    def maintain(self) -> list[Entry]:
        """Algorithm 1 step 4 (memory maintenance): eviction, then promotion / decay."""
        dropped = self.evict()
        self.promote_and_decay()
        return dropped

    def detach_(self) -> None:
        for e in self.entries:
            e.feature = e.feature.detach()
