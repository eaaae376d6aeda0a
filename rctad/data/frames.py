"""One frame of one stream: six decoded, resized, cropped (optionally corrupted) images plus its GT.

`FrameDataset[i]` is a map-style torch Dataset over records (no corruption: the hook needs the
stream's previous frame, so corrupted frames come through `frame(i, previous)` from the stream
loader). Items hold torch tensors with the per-slot shapes of docs/interfaces.md §1.
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from rctad.config import CAMERAS, MAP_CLASSES
from rctad.data.corrupt import CorruptFn, apply_hook
from rctad.data.image_cache import IMAGES
from rctad.data.images import ImageTransform, normalise, read_jpeg
from rctad.data.records import Boxes, SampleRecord
from rctad.errors import UserError


def box_tensor(boxes: Boxes) -> tuple[torch.Tensor, torch.Tensor]:
    """(N, 9) float32 x, y, z, w, l, h, yaw, vx, vy (NaN velocity -> 0) and vel_valid (N,) bool."""
    vel = np.asarray(boxes.velocity, dtype=np.float64).reshape(-1, 2)
    valid = np.isfinite(vel).all(axis=1)
    arr = np.concatenate([np.asarray(boxes.center).reshape(-1, 3), np.asarray(boxes.wlh).reshape(-1, 3),
                          np.asarray(boxes.yaw).reshape(-1, 1), np.where(valid[:, None], vel, 0.0)], axis=1)
    return torch.from_numpy(arr.astype(np.float32)), torch.from_numpy(valid)


def targets_of(rec: SampleRecord) -> dict:
    """The per-sample variable-size GT dict of docs/interfaces.md §1."""
    boxes, vel_valid = box_tensor(rec.boxes)
    lines = [(i, p) for i, c in enumerate(MAP_CLASSES) for p in rec.polylines.get(c, [])]
    points = np.stack([p for _, p in lines]).astype(np.float32) if lines else np.zeros((0, 0, 2), np.float32)
    return {
        "boxes": boxes, "vel_valid": vel_valid,
        "labels": torch.as_tensor(rec.boxes.label, dtype=torch.long),
        "instance": list(rec.boxes.instance),
        "num_pts": torch.as_tensor(rec.boxes.num_pts, dtype=torch.long),
        "agent_future": torch.as_tensor(rec.agent_future, dtype=torch.float32),
        "agent_future_mask": torch.as_tensor(rec.agent_future_mask, dtype=torch.bool),
        "map_labels": torch.as_tensor([i for i, _ in lines], dtype=torch.long),
        "map_points": torch.from_numpy(points),
        "future_boxes": [box_tensor(b)[0] for b in rec.future_boxes],
    }


class FrameDataset(Dataset):
    """Records -> frames at the network input size `image_hw` (H, W)."""

    def __init__(self, records: list[SampleRecord], dataroot: str | Path, image_hw: tuple[int, int],
                 corrupt: CorruptFn | None = None, decode_threads: int = 6):
        self.records = records
        self.root = Path(dataroot)
        self.image_hw = (int(image_hw[0]), int(image_hw[1]))
        self.corrupt = corrupt
        self.decode_threads = decode_threads
        self._pool = None

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, i: int) -> dict:
        return self.frame(i, None, corrupt=False)[0]

    def __getstate__(self):  # a thread pool does not cross process boundaries
        state = dict(self.__dict__)
        state["_pool"] = None
        return state

    def transform(self, rec: SampleRecord) -> ImageTransform:
        return ImageTransform(tuple(rec.image_hw), self.image_hw)

    def images(self, rec: SampleRecord) -> list[np.ndarray]:
        """Six (H, W, 3) uint8 BGR images at the network size, CAMERAS order."""
        tf = self.transform(rec)

        def decode(path):
            img = read_jpeg(self.root / path, tf.reduction)
            if img.shape[:2] != tf.decoded_hw:
                raise UserError(f"camera image '{self.root / path}' is {img.shape[1]}x{img.shape[0]} but its "
                                f"sample_data says {rec.image_hw[1]}x{rec.image_hw[0]}; fix the tables or the image")
            return tf.apply(img)

        def load(path):   # decoded once per process while it stays cached (rctad.data.image_cache)
            return IMAGES.get(self.root / path, (tf.src_hw, self.image_hw), lambda: decode(path))
        if self.decode_threads > 1:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(self.decode_threads)
            return list(self._pool.map(load, rec.cam_paths))
        return [load(p) for p in rec.cam_paths]

    def frame(self, i: int, previous: list | None, *, corrupt: bool = True, is_first: bool | None = None):
        """(item, delivered uint8 images) for record i; `previous` feeds the corruption hook."""
        rec = self.records[i]
        imgs, flags = apply_hook(self.corrupt if corrupt else None, self.images(rec), rec, previous)
        item = self._item(rec, normalise(imgs), flags, valid=True,
                          is_first=rec.index_in_scene == 0 if is_first is None else is_first)
        return item, imgs

    def padding(self) -> dict:
        """A `valid=False` slot: zero images, empty token and scene name, the GT of record 0 (never to be used)."""
        h, w = self.image_hw
        item = self._item(self.records[0], np.zeros((len(CAMERAS), 3, h, w), np.float32),
                          [False] * len(CAMERAS), valid=False, is_first=False)
        item["sample_token"], item["scene_name"] = "", ""
        return item

    def _item(self, rec: SampleRecord, images: np.ndarray, flags: list, *, valid: bool, is_first: bool) -> dict:
        tf = self.transform(rec)
        return {
            "images": torch.from_numpy(images),                                       # (6, 3, H, W)
            "intrinsics": torch.from_numpy(tf.intrinsics(rec.intrinsics).astype(np.float32)),  # (6, 3, 3)
            "cam_to_ego": torch.from_numpy(np.asarray(rec.cam_to_ego, dtype=np.float32)),     # (6, 4, 4)
            "ego_to_global": torch.from_numpy(np.asarray(rec.ego_to_global, dtype=np.float64)),  # (4, 4)
            "is_first": torch.tensor(bool(is_first)), "valid": torch.tensor(bool(valid)),
            "command": torch.tensor(int(rec.command), dtype=torch.long),
            "ego_history": torch.as_tensor(rec.ego_history, dtype=torch.float32),
            "ego_history_mask": torch.as_tensor(rec.ego_history_mask, dtype=torch.bool),
            "ego_future": torch.as_tensor(rec.ego_future, dtype=torch.float32),
            "ego_future_mask": torch.as_tensor(rec.ego_future_mask, dtype=torch.bool),
            "seg": torch.as_tensor(rec.seg, dtype=torch.float32),                      # (6, Hb, Wb)
            "corrupted": torch.tensor(flags, dtype=torch.bool),
            "targets": targets_of(rec), "sample_token": rec.token, "scene_name": rec.scene_name,
        }


_STACKED = ("images", "intrinsics", "cam_to_ego", "ego_to_global", "is_first", "valid", "command",
            "ego_history", "ego_history_mask", "ego_future", "ego_future_mask", "seg", "corrupted")


def collate(items: list[dict]) -> dict:
    """B slot items -> the batch dict of docs/interfaces.md §1."""
    batch = {k: torch.stack([it[k] for it in items]) for k in _STACKED}
    for k in ("targets", "sample_token", "scene_name"):
        batch[k] = [it[k] for it in items]
    return batch
