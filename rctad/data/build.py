"""`load_records`: from a dataroot + version + split to one `SampleRecord` per key frame, scene-ordered.

Scenes are ordered by name, samples by their `next` chain. Every label lives in the sample's ego
frame (the LIDAR_TOP ego pose, labels.py). `cam_to_ego` maps camera points into that frame: the
camera's calibration, then the camera's own ego pose at its timestamp, then the inverse of the
sample's pose (the sensor-to-lidar-ego chain BEVFormer / SparseDrive use), so ego motion between
the camera and lidar timestamps is accounted for. Results are cached (cache.py).
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from rctad.config import CAMERAS, DataConfig
from rctad.data import cache as record_cache
from rctad.data.bev import semantic_masks
from rctad.data.labels import (agent_futures, boxes_in_ego, driving_command, ego_to_global, ego_track,
                               global_boxes)
from rctad.data.maps import map_index, vector_polylines
from rctad.data.nusc import check_dataroot, open_nuscenes, scene_samples, split_scenes
from rctad.data.records import Boxes, SampleRecord
from rctad.errors import UserError
from rctad.geometry import BevGrid, invert_transform, make_transform

log = logging.getLogger(__name__)


def load_records(dataroot: str | Path, version: str, split: str, data_cfg: DataConfig | None = None,
                 *, use_cache: bool = True) -> list[SampleRecord]:
    """Records of a split, from the cache when its key matches, else built from the devkit and cached."""
    data_cfg = data_cfg or DataConfig()
    root = check_dataroot(dataroot, version)
    key = record_cache.cache_key(root, version, split, data_cfg)
    path = record_cache.cache_path(root, data_cfg, key)
    if use_cache:
        cached = record_cache.load(path, key)
        if cached is not None:
            return cached
    records = build_records(root, version, split, data_cfg)
    if use_cache:
        record_cache.save(path, key, records)
    return records


def build_records(root: Path, version: str, split: str, data_cfg: DataConfig) -> list[SampleRecord]:
    nusc = open_nuscenes(root, version)
    scenes = split_scenes(nusc, root, version, split)
    records: list[SampleRecord] = []
    for scene in scenes:
        records += scene_records(nusc, scene, root, data_cfg)
    if not records:
        raise UserError(f"split '{split}' of {version} has no samples; pick a split with scenes")
    log.info("built %d records of %d scenes (%s %s)", len(records), len(scenes), version, split)
    return records


def camera_info(nusc, sample: dict, ego_pose: np.ndarray):
    """Paths (6,), intrinsics (6, 3, 3), cam_to_ego (6, 4, 4) into the sample's ego frame, image (H, W)."""
    paths, ks, c2e, sizes = [], [], [], set()
    g2e = invert_transform(ego_pose)
    for cam in CAMERAS:
        if cam not in sample["data"]:
            raise UserError(f"sample {sample['token']} has no {cam} image; every sample needs all six cameras")
        sd = nusc.get("sample_data", sample["data"][cam])
        cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        pose = nusc.get("ego_pose", sd["ego_pose_token"])
        cam_pose = make_transform(pose["rotation"], pose["translation"])
        c2e.append(g2e @ cam_pose @ make_transform(cs["rotation"], cs["translation"]))
        ks.append(np.asarray(cs["camera_intrinsic"], dtype=np.float64).reshape(3, 3))
        paths.append(sd["filename"])
        sizes.add((int(sd["height"]), int(sd["width"])))
    if len(sizes) != 1:
        raise UserError(f"sample {sample['token']} has cameras of different sizes {sorted(sizes)}; not supported")
    return paths, np.stack(ks), np.stack(c2e), sizes.pop()


def scene_records(nusc, scene: dict, root: Path, cfg: DataConfig) -> list[SampleRecord]:
    """One record per key frame of a scene (futures and masks truncated at the scene end)."""
    samples = scene_samples(nusc, scene)
    poses = [ego_to_global(nusc, s) for s in samples]
    gbs = [global_boxes(nusc, s) for s in samples]
    location = nusc.get("log", scene["log_token"])["location"]
    index = map_index(str(root), location)
    grid = BevGrid(cfg.bev_range, tuple(cfg.bev_hw))
    n = len(samples)
    out = []
    for k, sample in enumerate(samples):
        pose = poses[k]
        boxes = boxes_in_ego(gbs[k], pose)
        fut, fut_mask = agent_futures(boxes.instance, gbs[k + 1:k + 1 + cfg.motion_steps], cfg.motion_steps, pose)
        ego_fut, ego_fut_mask = ego_track(poses, k, range(1, cfg.plan_steps + 1), pose)
        ego_hist, ego_hist_mask = ego_track(poses, k, range(-cfg.plan_history, 0), pose)
        paths, ks, c2e, hw = camera_info(nusc, sample, pose)
        out.append(SampleRecord(
            token=sample["token"], scene_token=scene["token"], scene_name=scene["name"], index_in_scene=k,
            timestamp=int(sample["timestamp"]), location=location, cam_paths=paths, intrinsics=ks,
            cam_to_ego=c2e, image_hw=hw, ego_to_global=pose, boxes=boxes,
            agent_future=fut, agent_future_mask=fut_mask,
            ego_future=ego_fut, ego_future_mask=ego_fut_mask,
            ego_history=ego_hist, ego_history_mask=ego_hist_mask,
            command=driving_command(ego_fut, ego_fut_mask),
            polylines=vector_polylines(index, pose, tuple(cfg.map_range_xy), cfg.map_points),
            future_boxes=[boxes_in_ego(gbs[k + t], pose) if k + t < n else Boxes.empty()
                          for t in range(1, cfg.plan_steps + 1)],
            seg=semantic_masks(index, pose, boxes, grid),
        ))
    return out
