"""Ego-status MLP planner baseline, in the spirit of AD-MLP (Zhai et al. 2023, "Rethinking the open-loop
evaluation of end-to-end autonomous driving in nuScenes"; Li et al. 2024, "Is ego status all you need
for open-loop end-to-end autonomous driving?"): no images, no map, no agents. It sees the ego's past
positions of the last 3 key frames (current ego frame, from the poses), the velocity and acceleration
finite-differenced from them, and the driving command, and is trained on the train split to output the
6 future waypoints. Its Table I row is labelled "ego status used".

Features (18,): past positions (3, 2) and their mask (3,), velocity now and one step back (2 x 2, m/s),
acceleration (2, m/s^2), command one-hot (3). Zero where the past is missing (scene start).
Model: 18 -> 64 -> 64 -> 12 MLP (ReLU), L1 loss on samples with a complete future, full-batch Adam,
seeded: the same seed gives the same plans.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from rctad.data.records import SampleRecord
from rctad.errors import UserError

DT = 0.5
STEPS = 6
INPUTS = ("past ego positions of the last 3 key frames, velocity and acceleration differenced from them, "
          "and the driving command; no images, map or agents (ego-status MLP baseline, AD-MLP spirit)")


def features(rec: SampleRecord) -> np.ndarray:
    """(18,) ego-status features of one sample (module doc)."""
    hist = np.asarray(rec.ego_history, float)            # (3, 2) oldest first, current frame
    mask = np.asarray(rec.ego_history_mask, bool)        # (3,)
    pts = np.concatenate([np.where(mask[:, None], hist, 0.0), np.zeros((1, 2))], axis=0)  # (4, 2), now last
    ok = np.concatenate([mask, [True]])
    v = np.zeros((2, 2))
    for j, (a, b) in enumerate(((2, 3), (1, 2))):        # v now, v one step back
        if ok[a] and ok[b]:
            v[j] = (pts[b] - pts[a]) / DT
    acc = (v[0] - v[1]) / DT if ok[1] and ok[2] and ok[3] else np.zeros(2)
    cmd = np.eye(3)[int(rec.command)]
    return np.concatenate([pts[:3].ravel(), mask.astype(float), v.ravel(), acc, cmd])


def _net() -> torch.nn.Module:
    return torch.nn.Sequential(torch.nn.Linear(18, 64), torch.nn.ReLU(), torch.nn.Linear(64, 64),
                               torch.nn.ReLU(), torch.nn.Linear(64, 2 * STEPS))


def fit(records: Sequence[SampleRecord], steps: int = 2000, seed: int = 0, lr: float = 1e-3) -> torch.nn.Module:
    """Train on the records with a complete 6-step future."""
    train = [r for r in records if np.asarray(r.ego_future_mask, bool)[:STEPS].all()]
    if not train:
        raise UserError("the training split has no sample with a complete 3 s future; pick a longer split")
    torch.manual_seed(seed)
    x = torch.as_tensor(np.stack([features(r) for r in train]), dtype=torch.float32)       # (N, 18)
    y = torch.as_tensor(np.stack([np.asarray(r.ego_future, float)[:STEPS].ravel() for r in train]),
                        dtype=torch.float32)                                               # (N, 12)
    net = _net()
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    for _ in range(steps):
        opt.zero_grad()
        loss = (net(x) - y).abs().mean()
        loss.backward()
        opt.step()
    return net.eval()


@torch.no_grad()
def predict(net: torch.nn.Module, records: Sequence[SampleRecord]) -> dict[str, np.ndarray]:
    """Sample token -> (6, 2) ego-frame plan for every record."""
    x = torch.as_tensor(np.stack([features(r) for r in records]), dtype=torch.float32)
    out = net(x).numpy().astype(np.float64).reshape(len(records), STEPS, 2)
    return {r.token: out[i] for i, r in enumerate(records)}


def write_plans(path: Path, plans: dict[str, np.ndarray], records: Sequence[SampleRecord]) -> None:
    from rctad.evaluation.predictions import write_jsonl
    write_jsonl(path, [{"sample_token": r.token, "command": int(r.command),
                        "plan": np.round(plans[r.token], 4).tolist(), "frame": "ego"} for r in records])
