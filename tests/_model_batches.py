"""Small random batches in the docs/interfaces.md format, for tests/model/test_model.py and benchmarks/rca_overhead.py."""
from __future__ import annotations

import math

import torch

from rctad.config import build_config
from rctad.geometry import make_transform, yaw_to_quat

CAM_YAWS = (0.0, -0.96, -1.92, math.pi, 1.92, 0.96)  # CAMERAS order


def tiny_cfg(**extra):
    sets = {"data.image_hw": (32, 88), "data.bev_hw": (12, 12), "data.bev_range": 24.0, "model.embed": 32,
            "model.heads": 4, "model.num_queries": 10, "model.max_instances": 6, "model.num_map_queries": 4,
            "model.decoder_layers": 1, "model.motion_modes": 3, "model.plan_modes": 2,
            "model.track_new_threshold": 0.05}
    sets.update(extra)
    return build_config("tiny", overrides=sets)


def _cam_to_ego(yaw: float) -> torch.Tensor:
    base = torch.tensor([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    c, s = math.cos(yaw), math.sin(yaw)
    t = torch.eye(4)
    t[:3, :3] = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ base
    t[:3, 3] = torch.tensor([1.0, 0.0, 1.5])
    return t


def ego_pose(x: float, yaw: float = 0.0) -> torch.Tensor:
    return torch.tensor(make_transform(yaw_to_quat(yaw), [x, 0.0, 0.0]), dtype=torch.float64)


def frame_batch(cfg, b: int = 2, t: int = 0, seed: int = 0, first=None, images=None) -> dict:
    """Frame t of b streams driving along +x at 5 m/s (stream i offset by 100 m * i)."""
    g = torch.Generator().manual_seed(seed * 1000 + t)
    h, w = cfg.data.image_hw
    k = torch.tensor([[40.0, 0.0, w / 2], [0.0, 40.0, h / 2], [0.0, 0.0, 1.0]])
    tpl, tm = cfg.data.plan_steps, cfg.data.motion_steps
    steps = torch.arange(1, tpl + 1, dtype=torch.float32)
    targets = []
    for _ in range(b):
        boxes = torch.tensor([[10.0, 2.0, 0.5, 2.0, 4.5, 1.6, 0.0, 4.0, 0.0],
                              [-6.0, -8.0, 0.5, 0.6, 0.6, 1.7, 0.0, 0.0, 0.0]])
        fut = boxes[:, None, :2] + boxes[:, None, 7:9] * 0.5 * torch.arange(1, tm + 1)[None, :, None]
        targets.append({"boxes": boxes, "labels": torch.tensor([0, 8]), "vel_valid": torch.tensor([True, True]),
                        "instance": ["a", "b"], "num_pts": torch.tensor([10, 5]),
                        "agent_future": fut, "agent_future_mask": torch.ones(2, tm, dtype=torch.bool),
                        "map_labels": torch.tensor([1]),
                        "map_points": torch.stack([torch.linspace(-20, 20, 20), torch.full((20,), 3.0)], -1)[None],
                        "future_boxes": [boxes.clone() for _ in range(tpl)]})
    hb, wb = cfg.data.bev_hw
    return {
        "images": torch.randn(b, 6, 3, h, w, generator=g) if images is None else images,
        "intrinsics": k.expand(b, 6, 3, 3).clone(),
        "cam_to_ego": torch.stack([_cam_to_ego(y) for y in CAM_YAWS]).expand(b, 6, 4, 4).clone(),
        "ego_to_global": torch.stack([ego_pose(100.0 * i + 2.5 * t) for i in range(b)]),
        "is_first": torch.tensor([t == 0] * b) if first is None else torch.as_tensor(first),
        "valid": torch.ones(b, dtype=torch.bool),
        "command": torch.tensor([2, 1][:b] + [2] * max(0, b - 2)),
        "ego_history": torch.stack([torch.tensor([[-7.5, 0.0], [-5.0, 0.0], [-2.5, 0.0]])] * b),
        "ego_history_mask": torch.tensor([[t >= 3, t >= 2, t >= 1]] * b),
        "ego_future": torch.stack([torch.stack([2.5 * steps, torch.zeros(tpl)], -1)] * b),
        "ego_future_mask": torch.ones(b, tpl, dtype=torch.bool),
        "seg": (torch.rand(b, 6, hb, wb, generator=g) > 0.8).float(),
        "corrupted": torch.zeros(b, 6, dtype=torch.bool),
        "targets": targets,
        "sample_token": [f"s{i}_{t}" for i in range(b)], "scene_name": [f"scene{i}" for i in range(b)],
    }
