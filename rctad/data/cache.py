"""The record cache: one `.npz` of plain arrays (no pickle) per (dataroot, version, split, settings).

The key covers the dataroot, version, split, the size and mtime of every table, `splits.json` and
map expansion file, `CODE_VERSION`, a digest of the record-building modules' source and the grid /
map / horizon settings; any change gives a new
key, so a stale cache is never read. Strings travel as one UTF-8 JSON blob inside the same file,
so a write is one atomic `os.replace`. Files are loaded with `allow_pickle=False`.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
from pathlib import Path

import numpy as np

from rctad.config import MAP_CLASSES, DataConfig
from rctad.data.nusc import source_signature
from rctad.data.records import Boxes, SampleRecord
from rctad.utils.io import atomic_path

CODE_VERSION = 1  # bump whenever record contents change meaning
log = logging.getLogger(__name__)
_RECORD_CODE = ("build.py", "labels.py", "maps.py", "bev.py", "nusc.py", "records.py", "cache.py")
_BOX_ARRAYS = ("center", "wlh", "yaw", "velocity", "label", "num_pts")
_FIXED = ("intrinsics", "cam_to_ego", "ego_to_global", "ego_future", "ego_future_mask",
          "ego_history", "ego_history_mask", "agent_future", "agent_future_mask")


def _settings(cfg: DataConfig) -> dict:
    return {"bev_range": float(cfg.bev_range), "bev_hw": list(cfg.bev_hw), "map_range_xy": list(cfg.map_range_xy),
            "map_points": int(cfg.map_points), "motion_steps": int(cfg.motion_steps),
            "plan_steps": int(cfg.plan_steps), "plan_history": int(cfg.plan_history)}


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:16]


def code_digest() -> str:
    """Digest of the modules whose code decides record contents (a changed file invalidates caches)."""
    here = Path(__file__).parent
    text = b"".join((here / f).read_bytes() for f in _RECORD_CODE)
    return hashlib.sha256(text).hexdigest()[:16]


def cache_key(root: Path, version: str, split: str, cfg: DataConfig) -> dict:
    return {"dataroot": str(Path(root).resolve()), "version": version, "split": split,
            "source": source_signature(root, version), "code_version": CODE_VERSION, "code": code_digest(),
            "settings": _settings(cfg)}


def cache_path(root: Path, cfg: DataConfig, key: dict) -> Path:
    """`<cache_dir or dataroot/.rctad_cache>/records-<version>-<split>-<settings>-<key>.npz`."""
    folder = Path(cfg.cache_dir) if cfg.cache_dir else Path(root) / ".rctad_cache"
    return folder / f"records-{key['version']}-{key['split']}-{_digest(key['settings'])}-{_digest(key)}.npz"


def load(path: Path, key: dict) -> list[SampleRecord] | None:
    """Records from a cache file whose stored key equals `key`; None when absent, stale or unreadable."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(arrays.pop("__meta__").tobytes().decode())
    except (OSError, ValueError, KeyError) as err:
        log.warning("ignoring unreadable record cache %s (%s)", path, err)
        return None
    if meta.get("key") != key:
        return None
    return unpack(arrays, meta)


def save(path: Path, key: dict, records: list[SampleRecord]) -> None:
    """Write atomically (temp file in the same folder, then os.replace); drop older keys of the same settings."""
    arrays, meta = pack(records)
    meta["key"] = key
    arrays["__meta__"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    try:
        with atomic_path(path, ".npz") as tmp, open(tmp, "wb") as f:
            np.savez(f, **arrays)
    except OSError as err:
        log.warning("could not write record cache %s (%s); set data.cache_dir to a writable folder", path, err)
        return
    prefix = path.name.rsplit("-", 1)[0]
    for old in path.parent.glob(f"{prefix}-*.npz"):
        if old != path:
            old.unlink(missing_ok=True)


def _pack_boxes(boxes: list[Boxes], name: str, arrays: dict, meta: dict) -> None:
    arrays[f"{name}_count"] = np.array([len(b) for b in boxes], dtype=np.int64)
    for field in _BOX_ARRAYS:
        parts = [np.asarray(getattr(b, field)) for b in boxes]
        arrays[f"{name}_{field}"] = np.concatenate(parts) if parts else np.zeros(0)
    meta[f"{name}_instance"] = [b.instance for b in boxes]
    meta[f"{name}_attribute"] = [b.attribute for b in boxes]


def _unpack_boxes(name: str, arrays: dict, meta: dict) -> list[Boxes]:
    bounds = np.concatenate([[0], np.cumsum(arrays[f"{name}_count"])])
    out = []
    for i in range(len(bounds) - 1):
        a, b = bounds[i], bounds[i + 1]
        fields = {f: arrays[f"{name}_{f}"][a:b] for f in _BOX_ARRAYS}
        out.append(Boxes(**fields, instance=meta[f"{name}_instance"][i], attribute=meta[f"{name}_attribute"][i]))
    return out


def pack(records: list[SampleRecord]) -> tuple[dict, dict]:
    """Records -> (arrays, JSON-able meta); `unpack` reverses it exactly."""
    arrays: dict[str, np.ndarray] = {}
    for f in _FIXED:
        parts = [np.asarray(getattr(r, f)) for r in records]
        arrays[f] = np.concatenate(parts) if f.startswith("agent_") else np.stack(parts)
    arrays["command"] = np.array([r.command for r in records], dtype=np.int64)
    arrays["index_in_scene"] = np.array([r.index_in_scene for r in records], dtype=np.int64)
    arrays["timestamp"] = np.array([r.timestamp for r in records], dtype=np.int64)
    arrays["image_hw"] = np.array([r.image_hw for r in records], dtype=np.int64)
    seg = np.stack([r.seg for r in records]).astype(bool)              # (S, C, H, W)
    arrays["seg_bits"] = np.packbits(seg, axis=-1)
    arrays["seg_shape"] = np.array(seg.shape[1:], dtype=np.int64)
    meta = {k: [getattr(r, k) for r in records] for k in ("token", "scene_token", "scene_name", "location", "cam_paths")}
    _pack_boxes([r.boxes for r in records], "boxes", arrays, meta)
    _pack_boxes([b for r in records for b in r.future_boxes], "future", arrays, meta)
    meta["future_per_record"] = len(records[0].future_boxes) if records else 0
    lines = [(MAP_CLASSES.index(c), p) for r in records for c in MAP_CLASSES for p in r.polylines.get(c, [])]
    arrays["poly_count"] = np.array([sum(len(r.polylines.get(c, [])) for c in MAP_CLASSES) for r in records])
    arrays["poly_label"] = np.array([c for c, _ in lines], dtype=np.int64)
    arrays["poly_points"] = np.stack([p for _, p in lines]) if lines else np.zeros((0, 0, 2))
    return arrays, meta


def unpack(arrays: dict, meta: dict) -> list[SampleRecord]:
    n = len(meta["token"])
    boxes = _unpack_boxes("boxes", arrays, meta)
    future = _unpack_boxes("future", arrays, meta)
    per = meta["future_per_record"]
    seg = np.unpackbits(arrays["seg_bits"], axis=-1, count=int(arrays["seg_shape"][-1])).astype(bool)
    box_bounds = np.concatenate([[0], np.cumsum(arrays["boxes_count"])])
    poly_bounds = np.concatenate([[0], np.cumsum(arrays["poly_count"])]).astype(np.int64)
    out = []
    for i in range(n):
        a, b = box_bounds[i], box_bounds[i + 1]
        polylines = {c: [] for c in MAP_CLASSES}
        for j in range(poly_bounds[i], poly_bounds[i + 1]):
            polylines[MAP_CLASSES[arrays["poly_label"][j]]].append(arrays["poly_points"][j])
        out.append(SampleRecord(
            token=meta["token"][i], scene_token=meta["scene_token"][i], scene_name=meta["scene_name"][i],
            index_in_scene=int(arrays["index_in_scene"][i]), timestamp=int(arrays["timestamp"][i]),
            location=meta["location"][i], cam_paths=list(meta["cam_paths"][i]),
            intrinsics=arrays["intrinsics"][i], cam_to_ego=arrays["cam_to_ego"][i],
            image_hw=tuple(int(v) for v in arrays["image_hw"][i]), ego_to_global=arrays["ego_to_global"][i],
            boxes=boxes[i], agent_future=arrays["agent_future"][a:b], agent_future_mask=arrays["agent_future_mask"][a:b],
            ego_future=arrays["ego_future"][i], ego_future_mask=arrays["ego_future_mask"][i],
            ego_history=arrays["ego_history"][i], ego_history_mask=arrays["ego_history_mask"][i],
            command=int(arrays["command"][i]), polylines=polylines,
            future_boxes=future[i * per:(i + 1) * per], seg=seg[i],
        ))
    return out
