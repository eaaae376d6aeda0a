"""Temporal Sequence Encoding (Eq. 9): a single-layer LSTM, hidden size = embed, over a history window.

Each sequence (one per agent track and mode, or one per ego mode) keeps the last T inputs and the LSTM
state (h, c) reached *before* the oldest of them. Every frame the LSTM runs from that carried state over
the window; when the window is full the oldest input leaves and the carried state advances by that one
step. The output H_t equals an LSTM run over the whole stream since the scene start, while backprop
reaches only the last T frames (motion history 6 for agents, planning history 3 for the ego).
Stored inputs and states are detached (stream state, not a graph).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn


@dataclass
class Sequence:
    window: list[torch.Tensor] = field(default_factory=list)   # past inputs, oldest first, each (S, C)
    carry: tuple[torch.Tensor, torch.Tensor] | None = None      # (h, c) each (S, C) before window[0]


class TemporalEncoder(nn.Module):
    """Eq. 9: (H_t^m, (h_t, c_t)) = LSTM(Q_t^m, (h_{t-1}, c_{t-1})), one LSTM shared by all modes."""

    def __init__(self, dim: int, history: int):
        super().__init__()
        if history < 1:
            raise ValueError(f"history must be >= 1 frame, got {history}")
        self.history = history
        self.lstm = nn.LSTM(dim, dim, num_layers=1, batch_first=True)

    def forward(self, x: torch.Tensor, seqs: list[Sequence | None]) -> tuple[torch.Tensor, list[Sequence]]:
        """x (N, S, C) current inputs of N sequences (S modes each) -> H (N, S, C) and updated sequences.

        The recurrence runs in fp32 outside autocast: oneDNN has no bf16 CPU LSTM for an fp32 carried
        state, and a carried state rounded to bf16 at every frame would drift over a scene."""
        with torch.autocast(x.device.type, enabled=False):
            return self._forward(x.float(), seqs)

    def _forward(self, x: torch.Tensor, seqs: list[Sequence | None]) -> tuple[torch.Tensor, list[Sequence]]:
        n, s, c = x.shape
        seqs = [q if q is not None else Sequence() for q in seqs]
        if n == 0:
            return x, seqs
        windows = [q.window + [x[i]] for i, q in enumerate(seqs)]              # each L_i x (S, C)
        lengths = torch.tensor([len(w) for w in windows], device=x.device)
        steps = int(lengths.max())
        h = torch.stack([q.carry[0] if q.carry else x.new_zeros(s, c) for q in seqs]).reshape(1, n * s, c)
        cc = torch.stack([q.carry[1] if q.carry else x.new_zeros(s, c) for q in seqs]).reshape(1, n * s, c)
        first = None
        for t in range(steps):
            inp = torch.stack([w[t] if t < len(w) else x.new_zeros(s, c) for w in windows])  # (N, S, C)
            _, (h_new, c_new) = self.lstm(inp.reshape(n * s, 1, c), (h, cc))
            live = (t < lengths).repeat_interleave(s).view(1, n * s, 1)
            h, cc = torch.where(live, h_new, h), torch.where(live, c_new, cc)
            if t == 0:
                first = (h.detach().reshape(n, s, c), cc.detach().reshape(n, s, c))
        out = h.reshape(n, s, c)
        new = []
        for i, (q, w) in enumerate(zip(seqs, windows)):
            w = [v.detach() for v in w]
            carry = q.carry
            if len(w) > self.history - 1:                                      # the oldest input leaves
                w, carry = w[1:], (first[0][i], first[1][i])
            new.append(Sequence(w, carry))
        return out, new
