"""The long-term Reliable Memory Bank B_t of RCA (Eq. 3 and Eq. 6).

Two parts, both per stream slot and stored detached:
- frames: (feature, R, pose) of the frames RCA accepted (reliable ones unchanged, repaired ones as
  f~_t), the last `capacity` of them; `best()` is the retrieval of Eq. 3, argmax_m R_m.
- instances: one embedding h^i per tracked instance id, updated by Eq. 6 with the learned gate
  gamma = g(R^i). An observation made at frame t is applied at the start of frame t + 1 (when the
  embedding is next used), so that the gate sits in the graph of the frame whose loss trains it.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn


@dataclass
class BankFrame:
    feature: torch.Tensor       # (C, H, W), detached
    reliability: float          # R_m
    pose: torch.Tensor          # (4, 4) float64 ego-to-global
    age: int = 0


class ReliabilityGate(nn.Module):
    """g of Eq. 6: a sigmoid-activated single linear layer mapping R^i in [0, 1] to gamma in [0, 1]."""

    def __init__(self):
        super().__init__()
        self.linear = nn.Linear(1, 1)

    def forward(self, r: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.linear(r.unsqueeze(-1))).squeeze(-1)  # (...,) -> (...,)


def instance_update(h: torch.Tensor, f: torch.Tensor, gamma: torch.Tensor) -> torch.Tensor:
    """Eq. 6: h_{t+1}^i = gamma_t^i h_t^i + (1 - gamma_t^i) f_t^i.  h, f (N, C); gamma (N,)."""
    g = gamma.unsqueeze(-1)                                                     # (N, 1)
    return g * h + (1.0 - g) * f


class MemoryBank:
    """Long-term memory of one stream slot."""

    def __init__(self, capacity: int):
        if capacity < 1:
            raise ValueError(f"memory bank capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self.frames: list[BankFrame] = []
        self.instances: dict[int, torch.Tensor] = {}             # id -> h (C,)
        self.pending: dict[int, tuple[torch.Tensor, float]] = {}  # id -> (f (C,), R^i) seen last frame

    def reset(self) -> None:
        self.frames, self.instances, self.pending = [], {}, {}

    def __len__(self) -> int:
        return len(self.frames)

    # ---- frames (Eq. 3) -------------------------------------------------------------------------
    def store(self, feature: torch.Tensor, reliability: float, pose: torch.Tensor) -> BankFrame:
        """Store an accepted frame; beyond capacity the oldest frame leaves."""
        frame = BankFrame(feature.detach(), float(reliability), pose.detach().clone())
        self.frames.append(frame)
        while len(self.frames) > self.capacity:
            self.frames.pop(0)
        return frame

    def best(self) -> BankFrame | None:
        """Eq. 3: m* = argmax_{m in B} R_m (ties: the most recent); None when the bank is empty."""
        if not self.frames:
            return None
        return max(reversed(self.frames), key=lambda m: m.reliability)

    def tick(self) -> None:
        for m in self.frames:
            m.age += 1

    # ---- instances (Eq. 6) ----------------------------------------------------------------------
    def observe(self, ids: list[int], feats: torch.Tensor, reliabilities: torch.Tensor) -> None:
        """Record this frame's instance features f_t^i (N, C) and reliabilities R_t^i (N,) for ids."""
        self.pending = {int(i): (feats[n].detach(), float(reliabilities[n]))
                        for n, i in enumerate(ids) if int(i) >= 0}

    def apply_pending(self, gate: ReliabilityGate) -> dict[int, torch.Tensor]:
        """Eq. 6 for every instance observed last frame; returns id -> h_{t+1} (in the gate's graph).

        A first observation initialises h to f. Instances not observed keep their embedding.
        """
        if not self.pending:
            return {}
        ids = sorted(self.pending)
        f = torch.stack([self.pending[i][0] for i in ids])                          # (N, C)
        r = torch.tensor([self.pending[i][1] for i in ids], device=f.device, dtype=f.dtype)
        h = torch.stack([self.instances.get(i, self.pending[i][0]) for i in ids])  # (N, C)
        new = instance_update(h, f, gate(r))                                        # (N, C)
        out = {i: new[n] for n, i in enumerate(ids)}
        self.instances.update({i: v.detach() for i, v in out.items()})
        self.pending = {}
        return out

    def forget(self, alive_ids: set[int]) -> None:
        """Drop embeddings of instances the tracker no longer carries."""
        self.instances = {i: h for i, h in self.instances.items() if i in alive_ids}

    def detach_(self) -> None:
        for m in self.frames:
            m.feature = m.feature.detach()
        self.instances = {i: h.detach() for i, h in self.instances.items()}
