"""Per-sample labels from the devkit tables, every one in that sample's ego frame.

The ego pose of a sample is the one of its LIDAR_TOP key-frame sample_data, as the devkit's
evaluators take it (`nuscenes.eval.common.loaders`). Boxes go global -> ego by the inverse pose
(the devkit's `box.translate(-t); box.rotate(q.inverse)`), velocities are the devkit's
`box_velocity` rotated into the ego frame, classes map through the devkit's
`category_to_detection_name`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rctad.config import COMMANDS, DETECTION_CLASSES
from rctad.data.records import Boxes
from rctad.geometry import invert_transform, make_transform, quat_to_matrix

_CLASS_INDEX = {name: i for i, name in enumerate(DETECTION_CLASSES)}
COMMAND_OFFSET_M = 2.0  # metrics.md: |lateral offset| at the last future step >= 2 m -> a turn


@dataclass
class GlobalBoxes:
    """The detection-class annotations of one sample in the global frame (N boxes)."""

    center: np.ndarray      # (N, 3)
    rotation: np.ndarray    # (N, 3, 3)
    wlh: np.ndarray         # (N, 3)
    velocity: np.ndarray    # (N, 3) global m/s, NaN where the devkit cannot estimate it
    label: np.ndarray       # (N,) long
    instance: list[str]
    num_pts: np.ndarray     # (N,) long
    attribute: list[str]

    def index_of(self) -> dict[str, int]:
        return {inst: i for i, inst in enumerate(self.instance)}


def ego_to_global(nusc, sample: dict) -> np.ndarray:
    """(4, 4) pose of the LIDAR_TOP key-frame sample_data of a sample."""
    sd = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
    pose = nusc.get("ego_pose", sd["ego_pose_token"])
    return make_transform(pose["rotation"], pose["translation"])


def global_boxes(nusc, sample: dict) -> GlobalBoxes:
    """Annotations of a sample that map to a detection class, in annotation order."""
    from nuscenes.eval.detection.utils import category_to_detection_name
    rows = []
    for ann_token in sample["anns"]:
        ann = nusc.get("sample_annotation", ann_token)
        name = category_to_detection_name(ann["category_name"])
        if name is None:
            continue
        attrs = [nusc.get("attribute", t)["name"] for t in ann["attribute_tokens"]]
        rows.append((ann, _CLASS_INDEX[name], nusc.box_velocity(ann_token), attrs[0] if attrs else ""))
    n = len(rows)
    return GlobalBoxes(
        center=np.array([r[0]["translation"] for r in rows], dtype=np.float64).reshape(n, 3),
        rotation=np.array([quat_to_matrix(r[0]["rotation"]) for r in rows]).reshape(n, 3, 3),
        wlh=np.array([r[0]["size"] for r in rows], dtype=np.float64).reshape(n, 3),
        velocity=np.array([r[2] for r in rows], dtype=np.float64).reshape(n, 3),
        label=np.array([r[1] for r in rows], dtype=np.int64),
        instance=[r[0]["instance_token"] for r in rows],
        num_pts=np.array([r[0]["num_lidar_pts"] + r[0]["num_radar_pts"] for r in rows], dtype=np.int64),
        attribute=[r[3] for r in rows],
    )


def boxes_in_ego(gb: GlobalBoxes, ego_pose: np.ndarray) -> Boxes:
    """Global boxes -> `Boxes` in the ego frame of `ego_pose` (4, 4 ego-to-global)."""
    g2e = invert_transform(ego_pose)
    rot = g2e[:3, :3]
    center = gb.center @ rot.T + g2e[:3, 3]                     # (N, 3)
    r = np.einsum("ij,njk->nik", rot, gb.rotation)              # (N, 3, 3)
    yaw = np.arctan2(r[:, 1, 0], r[:, 0, 0])                    # (N,)
    velocity = (gb.velocity @ rot.T)[:, :2]                     # (N, 2), NaN stays NaN
    return Boxes(center=center, wlh=gb.wlh.copy(), yaw=yaw, velocity=velocity, label=gb.label.copy(),
                 instance=list(gb.instance), num_pts=gb.num_pts.copy(), attribute=list(gb.attribute))


def to_ego_xy(points_global: np.ndarray, ego_pose: np.ndarray) -> np.ndarray:
    """(N, 3) global points -> (N, 2) ego xy."""
    g2e = invert_transform(ego_pose)
    return (points_global @ g2e[:3, :3].T + g2e[:3, 3])[:, :2]


def agent_futures(instances: list[str], future: list[GlobalBoxes], steps: int, ego_pose: np.ndarray):
    """Future centres (N, steps, 2) and mask (N, steps) of each instance at the following key frames.

    `future[t]` holds the boxes of the (t+1)-th following sample of the scene (shorter near its end);
    a step is valid where the instance is annotated in that sample.
    """
    n = len(instances)
    pos = np.zeros((n, steps, 2))
    mask = np.zeros((n, steps), dtype=bool)
    for t, gb in enumerate(future[:steps]):
        idx = gb.index_of()
        rows = [(i, idx[inst]) for i, inst in enumerate(instances) if inst in idx]
        if not rows:
            continue
        mine, theirs = (np.array(x) for x in zip(*rows))
        pos[mine, t] = to_ego_xy(gb.center[theirs], ego_pose)
        mask[mine, t] = True
    return pos, mask


def ego_track(poses: list[np.ndarray], index: int, offsets: range, ego_pose: np.ndarray):
    """Ego xy (len(offsets), 2) at scene sample `index + o` for o in offsets, with a validity mask."""
    out = np.zeros((len(offsets), 2))
    mask = np.zeros(len(offsets), dtype=bool)
    for k, o in enumerate(offsets):
        j = index + o
        if 0 <= j < len(poses):
            out[k] = to_ego_xy(poses[j][None, :3, 3], ego_pose)[0]
            mask[k] = True
    return out, mask


def driving_command(ego_future: np.ndarray, mask: np.ndarray) -> int:
    """Command from the GT future (metrics.md, VAD/SparseDrive rule), index into COMMANDS.

    The lateral offset is ego y (left positive) at the last future step; where the scene ends
    earlier the last valid step stands in (VAD's zero-padded offsets amount to the same), and a
    sample with no future at all is "go straight". y <= -2 m: turn right; y >= 2 m: turn left.
    """
    valid = np.flatnonzero(mask)
    if valid.size == 0:
        return COMMANDS.index("go_straight")
    lateral = float(ego_future[valid[-1], 1])
    if lateral <= -COMMAND_OFFSET_M:
        return COMMANDS.index("turn_right")
    if lateral >= COMMAND_OFFSET_M:
        return COMMANDS.index("turn_left")
    return COMMANDS.index("go_straight")
