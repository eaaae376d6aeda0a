"""The perturbed calibration of an export with a calibration fault (`extrinsic`) as nuScenes tables:
the level folder becomes a dataroot of its own, so any model that reads nuScenes tables sees the
wrong extrinsics.

Written into the level folder (inside the export's partial folder, so it appears atomically with
the rest):

- `<version>/calibrated_sensor.json`: every record of the dataroot, plus one new record per perturbed
  camera key frame: the original's sensor and intrinsics, its (rotation, translation) replaced by
  T @ D (T the original sensor-to-ego transform, D the camera's calibration offset from
  `faults.record_faults`: `alignment.extrinsic_delta` for `extrinsic`), token
  md5("rctad-extrinsic/<sample_data token>/<original token>").
- `<version>/sample_data.json`: every row of the dataroot; the rows of perturbed camera key frames
  point at their new calibrated_sensor record. Every other table: a symbolic link to the dataroot's.
- `samples/CAM_X` -> `../CAM_X` (relative: the level's own camera key frames, clean or not) and every
  other entry of the dataroot (`maps`, `sweeps`, `samples/LIDAR_TOP`, ...) linked to the dataroot's.

The dataroot's cam_to_ego chain is ego_pose @ T, so the new record gives cam_to_ego @ D, exactly
what the in-loader fault hands the model (`rctad.data.record_faults`); `rctad eval --images-from`
reads these tables back (`rctad.data.record_faults.calibration_from_export`). The export's
manifest flags those cameras with the fault's name (`extrinsic`) and severity.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from rctad.geometry import make_transform, matrix_to_quat
from rctad.utils.io import atomic_write_text

REWRITTEN = ("calibrated_sensor.json", "sample_data.json")


def perturbed_token(sample_data_token: str, calibrated_sensor_token: str) -> str:
    return hashlib.md5(f"rctad-extrinsic/{sample_data_token}/{calibrated_sensor_token}".encode()).hexdigest()


def perturbed_records(target, scenes, sample_data: list, calibrated: list) -> tuple[list, dict]:
    """(new calibrated_sensor records, {sample_data token: new calibrated_sensor token})."""
    sd_by_file = {r["filename"]: r for r in sample_data}
    cs_by_token = {r["token"]: r for r in calibrated}
    new, repoint = [], {}
    for scene in scenes:
        for kf in scene.frames:
            for cam, fault in enumerate(target.record_faults(scene.name, kf.index, len(scene.frames))):
                if fault is None or fault.delta is None:   # no calibration fault on this camera
                    continue
                sd = sd_by_file[kf.files[cam]]
                cs = cs_by_token[sd["calibrated_sensor_token"]]
                t = make_transform(cs["rotation"], cs["translation"]) @ fault.delta   # (4, 4)
                token = perturbed_token(sd["token"], cs["token"])
                new.append({**cs, "token": token, "translation": [float(v) for v in t[:3, 3]],
                            "rotation": matrix_to_quat(t[:3, :3])})
                repoint[sd["token"]] = token
    return new, repoint


def _symlink(target: str, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.link.tmp")
    tmp.unlink(missing_ok=True)
    os.symlink(target, tmp)
    os.replace(tmp, path)


def write_tables(target, scenes, dataroot: Path, version: str, level: Path) -> int:
    """Write the tables and links above into `level`; returns the number of perturbed cameras."""
    src = Path(dataroot) / version
    sample_data = json.loads((src / "sample_data.json").read_text())
    calibrated = json.loads((src / "calibrated_sensor.json").read_text())
    new, repoint = perturbed_records(target, scenes, sample_data, calibrated)
    tables = level / version
    tables.mkdir(parents=True, exist_ok=True)
    atomic_write_text(tables / "calibrated_sensor.json", json.dumps(calibrated + new, indent=0) + "\n")
    rows = [{**r, "calibrated_sensor_token": repoint[r["token"]]} if r["token"] in repoint else r for r in sample_data]
    atomic_write_text(tables / "sample_data.json", json.dumps(rows, indent=0) + "\n")
    for p in sorted(src.iterdir()):
        if p.name not in REWRITTEN:
            _symlink(os.path.abspath(p), tables / p.name)
    _link_dataroot(Path(dataroot), version, level)
    return len(new)


def _link_dataroot(dataroot: Path, version: str, level: Path) -> None:
    cameras = {p.name for p in level.iterdir() if p.is_dir() and p.name.startswith("CAM_")}
    for p in sorted(dataroot.iterdir()):
        if p.name == version or p.name.startswith("."):
            continue
        if p.name != "samples":
            _symlink(os.path.abspath(p), level / p.name)
            continue
        (level / "samples").mkdir(exist_ok=True)
        for sub in sorted(p.iterdir()):
            _symlink(f"../{sub.name}" if sub.name in cameras else os.path.abspath(sub), level / "samples" / sub.name)
