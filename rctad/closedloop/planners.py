"""What a closed-loop planner sees and the image-free planners.

Every planner has `name`, `needs_images`, `inputs` (a sentence for summary.json), `reset(episode)` at
an episode's start and `plan(obs) -> (6, 2)` waypoints at 0.5 s steps in the car's current ego frame.
The expert lives in expert.py, the checkpoint planner in model_planner.py.

The observation holds what eval's records hold at a key frame: the past ego positions of the last 3
key frames in the current ego frame (oldest first; masked before the episode's start), the driving
command, and for an image planner the six camera images (uint8 BGR at the network input, after the
corruption schedule) with their per-camera corrupted flags.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from rctad.closedloop.vehicle import CarState, to_frame
from rctad.errors import UserError

HISTORY = 3
COMMAND_AHEAD_S = 3.0     # the command looks this far along the route (at least 10 m)
COMMAND_LATERAL = 2.0     # m, as rctad.synth.motion.command_of


@dataclass
class Observation:
    k: int                            # key frame index
    step: int                         # 10 Hz step of the key frame
    state: CarState
    history: np.ndarray               # (3, 2)
    history_mask: np.ndarray          # (3,) bool
    command: int                      # 0 right, 1 left, 2 straight
    images: list | None = None        # six (H, W, 3) uint8 BGR, CAMERAS order
    corrupted: list = field(default_factory=lambda: [False] * 6)


def past(key_poses: list[np.ndarray], pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The last HISTORY key-frame poses before now in the frame of `pose` -> (3, 2), (3,) mask."""
    hist, mask = np.zeros((HISTORY, 2)), np.zeros(HISTORY, bool)
    prev = key_poses[-HISTORY:]
    if prev:
        pts = to_frame(np.stack([p[:2] for p in prev]), pose)
        hist[HISTORY - len(prev):], mask[HISTORY - len(prev):] = pts, True
    return hist, mask


def route_command(route_path, pose: np.ndarray, v: float) -> int:
    """The command from the route ahead: lateral offset of the route point COMMAND_AHEAD_S * v (>= 10 m)
    ahead, in the ego frame: <= -2 m right (0), >= 2 m left (1), else straight (2)."""
    from rctad.synth.frenet import project
    s = float(project(route_path, pose[None, :2], reach=1e9)[0][0])
    ahead = route_path.xy([s + max(10.0, COMMAND_AHEAD_S * v)])
    lateral = float(to_frame(ahead, pose)[0, 1])
    return 0 if lateral <= -COMMAND_LATERAL else (1 if lateral >= COMMAND_LATERAL else 2)


class ConstantVelocityPlanner:
    """rctad.evaluation.planning.constant_velocity_plan: the last half second's displacement, repeated."""
    name = "constant-velocity"
    needs_images = False
    inputs = "the past ego positions (the last 0.5 s displacement, repeated)"

    def reset(self, episode) -> None:
        pass

    def plan(self, obs: Observation) -> np.ndarray:
        from rctad.evaluation.planning import constant_velocity_plan
        return constant_velocity_plan(obs.history, obs.history_mask)


class EgoMLPPlanner:
    """The ego-status MLP baseline (rctad.baselines.ego_mlp), fitted on a synthetic set's train split."""
    name = "ego-mlp"
    needs_images = False

    def __init__(self, net, fitted_on: str):
        self.net = net
        self.inputs = f"ego status only (rctad.baselines.ego_mlp), fitted on {fitted_on}"

    def reset(self, episode) -> None:
        pass

    def plan(self, obs: Observation) -> np.ndarray:
        from rctad.baselines import ego_mlp
        rec = SimpleNamespace(token="now", ego_history=obs.history, ego_history_mask=obs.history_mask,
                              command=obs.command)
        return ego_mlp.predict(self.net, [rec])["now"]


def fit_ego_mlp(dataroot: str | None, version: str | None, seed: int) -> EgoMLPPlanner:
    """Fit the ego-status MLP on the train split of a synthetic set (as `rctad baseline ego-mlp`)."""
    if not dataroot:
        raise UserError("--baseline ego-mlp fits on a set's train split: pass --dataroot (a `rctad synth` set)")
    from rctad.baselines import ego_mlp
    from rctad.config import build_config
    from rctad.pipeline import ensure_dataroot, split_records
    cfg = build_config("tiny", overrides={"data.dataroot": dataroot, **({"data.version": version} if version else {})})
    cfg, root = ensure_dataroot(cfg, announce=False)
    net = ego_mlp.fit(split_records(cfg, root, cfg.data.train_split), seed=seed)
    return EgoMLPPlanner(net, f"{root} ({cfg.data.train_split})")
