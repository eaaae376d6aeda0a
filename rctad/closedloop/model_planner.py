"""A checkpoint as a closed-loop planner: one stream (batch of 1), its temporal state carried from key
frame to key frame and reset at an episode's start, exactly as eval runs a scene (runner._predict).

Images: the six cameras are rendered at the width of the network input with the rig's calibration
(rctad.synth.rig.cameras at the stored aspect, 16:9), then the bottom H rows kept: the same pixel
mapping eval applies to a stored image (rctad.data.images.ImageTransform: scale to width W, keep the
bottom H rows), drawn at that size instead of decoded from a 1600 x 900 JPEG and resized (no JPEG
loss, the renderer's own anti-aliasing instead of the resize's). The corruption schedule then acts on
those uint8 BGR images, as the data layer's hook does in eval.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from rctad.closedloop.planners import Observation
from rctad.data.images import ImageTransform

STORED_HW = (900, 1600)          # the aspect `rctad synth` writes at (its default size)


def render_hw(net_hw: tuple[int, int]) -> tuple[int, int]:
    """The render size whose bottom rows are the network input (width W, the stored 16:9 aspect)."""
    return ImageTransform(STORED_HW, tuple(net_hw)).scaled_hw


class CheckpointPlanner:
    needs_images = True

    def __init__(self, checkpoint: Path, overrides: dict | None = None):
        from rctad.runtime.model_io import load_model_for_eval
        self.model, self.cfg = load_model_for_eval(Path(checkpoint), dict(overrides or {}), torch.device("cpu"))
        if not self.cfg.planner.enabled:
            from rctad.errors import UserError
            raise UserError(f"checkpoint '{checkpoint}' has no planner (planner.enabled = false): it cannot drive")
        self.name = f"checkpoint:{Path(checkpoint).stem}" + ("" if self.cfg.rca.enabled else " (RCA off)")
        self.inputs = "camera images, the driving command and the past ego positions (as in eval)"
        self.net_hw = tuple(self.cfg.data.image_hw)
        self.hw = render_hw(self.net_hw)
        self.transform = ImageTransform(self.hw, self.net_hw)
        self.state = None
        self.last_reliability: dict = {}

    def reset(self, episode) -> None:
        self.state = self.model.init_state(1)
        self.first = True

    def intrinsics(self) -> np.ndarray:
        from rctad.synth.rig import cameras
        return np.stack([self.transform.intrinsics(c.intrinsic) for c in cameras(self.hw)])

    def crop(self, image: np.ndarray) -> np.ndarray:
        return self.transform.apply(image)

    @torch.no_grad()
    def plan(self, obs: Observation) -> np.ndarray:
        batch = self._batch(obs)
        out, self.state = self.model(batch, self.state)
        self.first = False
        rel = out.get("reliability")
        self.last_reliability = rel[0] if isinstance(rel, list) and rel and isinstance(rel[0], dict) else {}
        return out["plan_selected"][0].double().numpy()

    def _batch(self, obs: Observation) -> dict:
        from rctad.data.images import normalise
        from rctad.synth.rig import cameras
        from rctad.synth.render import ego_to_global
        cams = cameras(self.hw)
        h, w = self.net_hw
        one = lambda a, dt=torch.float32: torch.as_tensor(np.asarray(a), dtype=dt)[None]   # noqa: E731
        return {
            "images": torch.from_numpy(normalise(obs.images))[None],
            "intrinsics": one(self.intrinsics()), "cam_to_ego": one(np.stack([c.cam_to_ego for c in cams])),
            "ego_to_global": one(ego_to_global(obs.state.pose), torch.float64),
            "is_first": torch.tensor([self.first]), "valid": torch.tensor([True]),
            "command": torch.tensor([obs.command], dtype=torch.long),
            "ego_history": one(obs.history), "ego_history_mask": one(obs.history_mask, torch.bool),
            "ego_future": torch.zeros(1, 6, 2), "ego_future_mask": torch.zeros(1, 6, dtype=torch.bool),
            "corrupted": torch.tensor([obs.corrupted], dtype=torch.bool),
            "sample_token": [f"closedloop-{obs.k}"], "scene_name": ["closedloop"],
            "image_hw": (h, w),
        }
