"""Record faults on the frame records: a camera with a timing fault (`lag`) reads another key
frame's file, a calibration fault (`extrinsic`) changes the camera-to-ego transform the model is given.

`apply_record_faults(schedule, records)` returns new records and, per sample token, which cameras
it changed: the records stage of `rctad.corruptions.faults.apply_to_frame` (each camera's source
frame and calibration offset) turned into camera paths and cam_to_ego; no fault is named here.
Only a schedule that can pick a record fault (`lag` or `extrinsic`: the type itself, `alignment`,
`all` or a list holding one) changes anything; for every other schedule the records come back as
they are. The stream then reads the lagged file exactly as the export links it (the same file, decoded
and resized by the same code) and hands the perturbed transform to the model; the labels, which the
evaluation scores against, come from the unchanged records. Rules and magnitudes:
`rctad.corruptions.alignment`.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from rctad.data.records import SampleRecord
from rctad.errors import UserError


def apply_record_faults(schedule, records: list[SampleRecord]) -> tuple[list[SampleRecord], dict[str, list[bool]]]:
    """(records with the faults applied, {sample token: per-camera changed flags} for changed frames)."""
    from rctad.corruptions.faults import perturb_cam_to_ego, record_faults
    if schedule is None or not schedule.has_record_faults():
        return records, {}
    by_scene: dict[str, dict[int, SampleRecord]] = {}
    for r in records:
        by_scene.setdefault(r.scene_name, {})[r.index_in_scene] = r
    out, flags = [], {}
    for r in records:
        frames = by_scene[r.scene_name]
        faults = record_faults(schedule, r.scene_name, r.index_in_scene, max(frames) + 1)
        if not any(f is not None for f in faults):
            out.append(r)
            continue
        paths, c2e = list(r.cam_paths), np.array(r.cam_to_ego, dtype=np.float64, copy=True)   # (6,), (6, 4, 4)
        for cam, fault in enumerate(faults):
            if fault is None:
                continue
            if fault.source_frame is not None:   # timing: the capture of another key frame
                if fault.source_frame not in frames:
                    raise UserError(f"{fault.type}: scene {r.scene_name} lacks key frame {fault.source_frame} in this "
                                    f"split; evaluate a split holding whole scenes")
                paths[cam] = frames[fault.source_frame].cam_paths[cam]
            if fault.delta is not None:          # calibration: cam_to_ego @ D
                c2e[cam] = perturb_cam_to_ego(c2e[cam], fault.delta)
        out.append(dataclasses.replace(r, cam_paths=paths, cam_to_ego=c2e))
        flags[r.token] = [f is not None for f in faults]
    return out, flags


def calibration_from_export(folder, records: list[SampleRecord]) -> list[SampleRecord]:
    """Records whose cam_to_ego follow the calibration tables of an exported level folder, if it has
    them (an `extrinsic` export, `rctad.corruptions.export_tables`); otherwise unchanged.

    For a camera whose exported sample_data row points at another calibrated_sensor record than the
    dataroot's, cam_to_ego becomes cam_to_ego @ T^-1 @ T' (T, T' the dataroot's and the exported
    sensor-to-ego transforms), which is cam_to_ego @ D up to float64 rounding."""
    import json
    from pathlib import Path

    from rctad.geometry import invert_transform, make_transform

    folder = Path(folder)
    meta = folder / "export.json"
    if not meta.is_file():
        return records
    spec = json.loads(meta.read_text())
    tables, source = folder / spec["version"], Path(spec["dataroot"]) / spec["version"]
    if not (tables / "calibrated_sensor.json").is_file():
        return records
    if not (source / "sample_data.json").is_file():
        raise UserError(f"--images-from '{folder}' carries a perturbed calibration made from '{spec['dataroot']}', "
                        f"which is gone; export again from the dataroot you evaluate")

    def load(root):
        cs = {r["token"]: r for r in json.loads((root / "calibrated_sensor.json").read_text())}
        return cs, {r["filename"]: r["calibrated_sensor_token"] for r in json.loads((root / "sample_data.json").read_text())}
    cs_new, sd_new = load(tables)
    cs_old, sd_old = load(source)
    out = []
    for r in records:
        c2e = None
        for cam, path in enumerate(r.cam_paths):
            new, old = sd_new.get(path), sd_old.get(path)
            if new is None or new == old:
                continue
            if c2e is None:
                c2e = np.array(r.cam_to_ego, dtype=np.float64, copy=True)
            t_old = make_transform(cs_old[old]["rotation"], cs_old[old]["translation"])
            t_new = make_transform(cs_new[new]["rotation"], cs_new[new]["translation"])
            c2e[cam] = c2e[cam] @ (invert_transform(t_old) @ t_new)
        out.append(r if c2e is None else dataclasses.replace(r, cam_to_ego=c2e))
    return out
