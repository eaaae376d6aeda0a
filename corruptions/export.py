"""Writing one corrupted copy of a split's camera key frames in nuScenes-C's layout, atomically.

Layout (RoboBEV `corruptions/tools/generate_dataset.py`): `<out>/<Type>/<level>/<CAM_X>/<file name>`,
one file per camera key frame of the split. Only the corrupted images are rewritten (JPEG); every
other one is a symbolic link to the dataroot's own file, and a camera that a schedule makes repeat
an earlier frame (`stuck`, or a timing fault such as `lag`) links to that frame's file. Beside the cameras: `manifest.csv` (one row
per image: scene, frame, sample_token, camera, file, corrupted, type, severity; type and severity
are those applied, empty where clean) and `export.json` (what was asked for). A schedule that can
pick a calibration fault (`extrinsic`) also writes the perturbed calibration as nuScenes tables and
makes the folder a dataroot of its own (`export_tables`).

Atomic and resumable: everything is written under `<out>/.partial-<Type>-<level>/`, files by
temp-file-and-rename and links by link-and-rename, scene by scene in time order; a scene is done
when its rows are written to `.scenes/<scene>.csv`. A rerun with the same settings skips the done
scenes and redoes the rest (deterministic, so the bytes are those of an uninterrupted run); at the
end the manifest is written and the folder renamed to `<Type>/<level>`. A finished folder is never
touched again; a partial or finished one made with other settings is refused.
"""
from __future__ import annotations

import csv
import io
import json
import os
import shutil
from pathlib import Path
from typing import Callable, Optional

import cv2
import numpy as np

from rctad.errors import UserError
from rctad.utils.io import atomic_write_bytes, atomic_write_text

MANIFEST_COLUMNS = ("scene", "frame", "sample_token", "camera", "file", "corrupted", "type", "severity")
JPEG_QUALITY = 95  # mmcv.imwrite's default, with which RoboBEV wrote nuScenes-C
ProgressFn = Callable[[int], None]  # called with the number of images just finished


def level_dir(out: Path, folder: str, level: str) -> Path:
    return Path(out) / folder / level


def partial_dir(out: Path, folder: str, level: str) -> Path:
    return Path(out) / f".partial-{folder}-{level}"


def rel_file(dataroot_file: str) -> str:
    """`samples/CAM_FRONT/x.jpg` -> `CAM_FRONT/x.jpg` (the camera folder and the file name)."""
    p = Path(dataroot_file)
    return f"{p.parent.name}/{p.name}"


def _link(target: Path, path: Path) -> None:
    """A symbolic link `path` -> `target` (absolute), made atomically (link aside, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.link.tmp")
    tmp.unlink(missing_ok=True)
    os.symlink(os.path.abspath(target), tmp)
    os.replace(tmp, path)


def encode_jpeg(image: np.ndarray, what: str = "an image") -> bytes:
    """The bytes the export writes for a corrupted image (OpenCV JPEG, quality JPEG_QUALITY); the
    loader's form of nuScenes-C (`rctad.data.stored_corrupt`) decodes these same bytes."""
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise UserError(f"OpenCV could not encode {what} as JPEG")
    return data.tobytes()


def _write_jpeg(path: Path, image: np.ndarray) -> None:
    atomic_write_bytes(path, encode_jpeg(image, str(path)))


def _read(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise UserError(f"camera image '{path}' is missing or not decodable; restore the dataset's samples/ folder")
    return image


def _start(final: Path, partial: Path, spec: dict) -> bool:
    """False when `final` is already complete with this spec; creates or checks `partial`."""
    spec = json.loads(json.dumps(spec))
    for folder in (final, partial):
        meta = folder / "export.json"
        if folder.exists():
            if not meta.is_file() or json.loads(meta.read_text()) != spec:
                raise UserError(f"'{folder}' holds an export made with other settings (or none); delete it, "
                                f"or rerun with the settings in its export.json")
            if folder == final:
                return False
    if not partial.exists():
        partial.mkdir(parents=True)
        atomic_write_text(partial / "export.json", json.dumps(spec, indent=2) + "\n")
    return True


class _Stream:
    """Six cameras' delivered images of the previous frame, decoded only when a schedule needs them."""

    def __init__(self):
        self.arrays: list = [None] * 6     # delivered array (None: not decoded yet)
        self.sources: list = [None] * 6    # the file that holds exactly the delivered image, or None

    def images(self) -> Optional[list]:
        if self.sources[0] is None and self.arrays[0] is None:
            return None
        return [a if a is not None else _read(s) for a, s in zip(self.arrays, self.sources)]


def _export_scene(target, scene, dataroot: Path, partial: Path) -> list[list]:
    rows, stream = [], _Stream()
    n = len(scene.frames)
    for kf in scene.frames:
        src = [dataroot / f for f in kf.files]
        dst = [partial / rel_file(f) for f in kf.files]
        if target.any_corrupted(scene.name, kf.index, n):
            images = [_read(p) for p in src]
            previous = stream.images() if kf.index > 0 else None
            out, flags, applied = target.deliver(images, scene.name, kf.index, n, previous)
        else:
            images, previous, out, flags, applied = None, None, [None] * 6, [False] * 6, [None] * 6
        new = _Stream()
        lagged = _timing_sources(target, scene, kf.index, n, dataroot) if images is not None else {}
        for cam in range(6):
            source = lagged.get(cam) or _source_of(out[cam], images, cam, src, previous, stream)
            if source is not None:
                _link(source, dst[cam])
            else:
                _write_jpeg(dst[cam], out[cam])
            new.sources[cam], new.arrays[cam] = source, (None if source is not None else out[cam])
            kind, sev = applied[cam] or ("", "")
            rows.append([scene.name, kf.index, kf.sample_token, Path(kf.files[cam]).parent.name,
                         rel_file(kf.files[cam]), int(flags[cam]), kind, sev])
        stream = new
    return rows


def _timing_sources(target, scene, frame: int, n: int, dataroot: Path) -> dict[int, Path]:
    """camera -> the other key frame's file a camera with a timing fault (`lag`) delivers (faults.record_faults)."""
    faults = target.record_faults(scene.name, frame, n) if hasattr(target, "record_faults") else []
    return {cam: dataroot / scene.frames[f.source_frame].files[cam]
            for cam, f in enumerate(faults) if f is not None and f.source_frame is not None}


def _source_of(result, images, cam, src, previous, stream) -> Optional[Path]:
    """The existing file that holds exactly `result` (a clean or repeated image), else None."""
    if images is None or result is images[cam]:
        return src[cam]
    if np.array_equal(result, images[cam]):
        return src[cam]
    if previous is not None and stream.sources[cam] is not None and np.array_equal(result, previous[cam]):
        return stream.sources[cam]
    return None


def export_level(target, scenes: list, dataroot: Path, out: Path, spec: dict,
                 progress: Optional[ProgressFn] = None) -> Path:
    """Write `<out>/<target.folder>/<target.level>` (module docstring); returns that folder."""
    final, partial = level_dir(out, target.folder, target.level), partial_dir(out, target.folder, target.level)
    if not _start(final, partial, spec):
        if progress is not None:
            progress(sum(6 * len(s.frames) for s in scenes))
        return final
    done = partial / ".scenes"
    done.mkdir(exist_ok=True)
    for scene in scenes:
        marker = done / f"{scene.name}.csv"
        if not marker.is_file():
            atomic_write_text(marker, _csv(_export_scene(target, scene, Path(dataroot), partial), header=False))
        if progress is not None:
            progress(6 * len(scene.frames))
    if getattr(target, "perturbs_calibration", False):   # extrinsic: the perturbed calibration goes into tables
        from .export_tables import write_tables
        write_tables(target, scenes, Path(dataroot), spec["version"], partial)
    _finish(partial, final, scenes)
    return final


def _finish(partial: Path, final: Path, scenes: list) -> None:
    parts = [(partial / ".scenes" / f"{s.name}.csv").read_text() for s in scenes]
    atomic_write_text(partial / "manifest.csv", _csv([], header=True) + "".join(parts))
    shutil.rmtree(partial / ".scenes")
    for stray in partial.rglob(".*.tmp"):  # left by a kill between a temp file's creation and its rename
        stray.unlink()
    final.parent.mkdir(parents=True, exist_ok=True)
    os.rename(partial, final)


def _csv(rows: list, *, header: bool) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    if header:
        writer.writerow(MANIFEST_COLUMNS)
    writer.writerows(rows)
    return buf.getvalue()


def read_manifest(folder: Path) -> dict[tuple[str, str], bool]:
    """(sample_token, camera) -> corrupted, from a level folder's manifest.csv (checked: rctad.schemas.manifest)."""
    from rctad.schemas.manifest import read_manifest as checked
    return checked(Path(folder))
