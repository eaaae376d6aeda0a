"""Reading a split's camera images from a nuScenes-C-layout folder instead of the dataroot.

A level folder (RoboBEV's `<root>/<Type>/<easy|mid|hard>/`, or ours `<root>/<type>/<severity>/`)
holds `<CAM_X>/<file name>` for every camera key frame, the camera folder being the last folder of
the image's path in the dataroot (RoboBEV `.../pipelines/custom_loading.py`). Everything else (tables,
labels, calibration) still comes from the dataroot, except the camera calibration of an `extrinsic`
export, which is read from the folder's own tables (`record_faults.calibration_from_export`). `redirect` points each record's six camera paths
into the folder; `ManifestFlags` is the stream hook that leaves the images as read and reports,
per camera, whether the folder's `manifest.csv` says it is corrupted. A folder without a manifest
(a downloaded nuScenes-C) counts every image as corrupted: RoboBEV re-encoded all of them.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

from rctad.errors import UserError

CAMERA_PREFIX = "CAM_"


def level_file(folder: Path, dataroot_path: str) -> Path:
    p = Path(dataroot_path)
    return Path(folder) / p.parent.name / p.name


def is_level_folder(folder: Path) -> bool:
    return Path(folder).is_dir() and any(p.is_dir() and p.name.startswith(CAMERA_PREFIX) for p in Path(folder).iterdir())


def level_folders(root: Path) -> list[tuple[str, str, Path]]:
    """(type, severity, folder) for every `<type>/<severity>/` level folder under a nuScenes-C root."""
    found = []
    for t in sorted(p for p in Path(root).iterdir() if p.is_dir() and not p.name.startswith(".")):
        found += [(t.name, s.name, s) for s in sorted(t.iterdir()) if is_level_folder(s)]
    return found


def level_record(folder: Path) -> dict:
    """The run record of images read from level folder `<root>/<type>/<level>`: `type` and `level` (the
    folder names), `severity` an integer (ours, or RoboBEV's 2 / 4 / 5 ... for a nuScenes-C level, so
    tables and figures sort it; None for another name), `images_from` (absolute) and, from its
    export.json, the `frames`, `cameras` and `seed` it was made with."""
    import json
    from rctad.corruptions import nuscenes_c
    folder = Path(folder)
    type_, level = folder.parent.name, folder.name
    meta = folder / "export.json"
    extra = json.loads(meta.read_text()) if meta.is_file() else {}
    if level.isdigit():
        severity = int(level)
    elif type_ in nuscenes_c.LEVELS and level in nuscenes_c.LEVEL_NAMES:
        severity = nuscenes_c.get(type_).severities[nuscenes_c.level_index(level)]
    else:
        severity = None
    return {"type": type_, "severity": severity, "level": level, "images_from": str(folder.resolve()),
            **{k: extra[k] for k in ("frames", "cameras", "seed") if k in extra}}


def check_folder(folder: Path, records) -> None:
    """One line naming what is missing unless `folder` has the image of every camera of every record."""
    folder = Path(folder)
    if not folder.is_dir():
        raise UserError(f"--images-from '{folder}' is not a directory; pass a nuScenes-C level folder like "
                        f"nuScenes-C/Fog/mid (holding CAM_FRONT/, CAM_BACK/, ...)")
    if not is_level_folder(folder):
        raise UserError(f"--images-from '{folder}' is not nuScenes-C layout: it has no CAM_* folders; pass a "
                        f"level folder <root>/<Type>/<easy|mid|hard> (or a root holding such folders)")
    for rec in records:
        for path in rec.cam_paths:
            if not level_file(folder, path).exists():
                raise UserError(f"--images-from '{folder}' lacks {Path(path).parent.name}/{Path(path).name} "
                                f"(sample {rec.token}); it was made from another split or dataset, or is incomplete")


def redirect(folder: Path, records) -> list:
    """Records whose camera paths point into `folder` (absolute; everything else unchanged)."""
    folder = Path(folder).resolve()
    return [dataclasses.replace(r, cam_paths=[str(level_file(folder, p)) for p in r.cam_paths]) for r in records]


class ManifestFlags:
    """Stream hook: the images as read, flagged from the folder's manifest (all True without one)."""

    def __init__(self, folder: Path):
        path = Path(folder) / "manifest.csv"
        self.flags: dict | None = None
        if path.is_file():
            from rctad.schemas.manifest import read_manifest
            self.flags = read_manifest(Path(folder))

    def __call__(self, images, record, frame_index, previous):
        if self.flags is None:
            return images, [True] * len(images)
        cams = [Path(p).parent.name for p in record.cam_paths]
        return images, [self.flags.get((record.token, c), False) for c in cams]


def images_from(folder: Path, records) -> tuple[list, ManifestFlags]:
    """(redirected records, the flag hook) for one level folder; UserError unless it fits the records."""
    from rctad.data.record_faults import calibration_from_export
    check_folder(folder, records)
    return redirect(folder, calibration_from_export(folder, records)), ManifestFlags(folder)
