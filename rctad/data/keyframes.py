"""Which files are the camera key frames of a split, read from the devkit's tables.

The same code path serves real nuScenes and `rctad synth` output: scenes of the split (ordered by
name), their samples along the `next` chain, and for each sample the six cameras' `sample_data`
rows (`is_key_frame` true), whose `filename` is the JPEG relative to the dataroot.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from rctad.config import CAMERAS
from rctad.data.nusc import open_nuscenes, scene_samples, split_scenes
from rctad.errors import UserError


@dataclass(frozen=True)
class KeyFrame:
    """One sample: its token, index in the scene and the six camera files (CAMERAS order)."""

    sample_token: str
    index: int
    files: tuple      # (6,) paths relative to the dataroot
    hw: tuple         # (6,) (H, W) from sample_data


@dataclass(frozen=True)
class SceneFrames:
    name: str
    frames: tuple     # KeyFrame, in time order


def camera_keyframes(dataroot: str | Path, version: str, split: str) -> list[SceneFrames]:
    """The split's scenes with their key-frame camera files (UserError on a bad dataroot or split)."""
    nusc = open_nuscenes(dataroot, version)
    scenes = []
    for scene in split_scenes(nusc, dataroot, version, split):
        frames = []
        for k, sample in enumerate(scene_samples(nusc, scene)):
            files, hw = [], []
            for cam in CAMERAS:
                if cam not in sample["data"]:
                    raise UserError(f"sample {sample['token']} has no {cam} image; every sample needs all six cameras")
                sd = nusc.get("sample_data", sample["data"][cam])
                if not sd.get("is_key_frame", True):
                    raise UserError(f"sample_data {sd['token']} of sample {sample['token']} is not a key frame; "
                                    f"the tables are inconsistent")
                files.append(sd["filename"])
                hw.append((int(sd["height"]), int(sd["width"])))
            frames.append(KeyFrame(sample["token"], k, tuple(files), tuple(hw)))
        scenes.append(SceneFrames(scene["name"], tuple(frames)))
    if not any(s.frames for s in scenes):
        raise UserError(f"split '{split}' of {version} has no samples; pick a split with scenes")
    return scenes
