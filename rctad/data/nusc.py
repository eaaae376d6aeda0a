"""Opening a nuScenes dataroot through the unmodified devkit, with one-line errors for bad input.

The same code path serves real nuScenes (v1.0-mini, v1.0-trainval) and `rctad synth` output:
the 13 tables under `<dataroot>/<version>/`, the map expansion JSONs under `maps/expansion/`.
Splits come from `<dataroot>/<version>/splits.json` when it defines the split, else from the
devkit's `create_splits_scenes()`.
"""
from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path
from typing import Any, Iterator

from rctad.errors import UserError

TABLES = (
    "category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor",
    "ego_pose", "log", "scene", "sample", "sample_data", "sample_annotation", "map",
)
SPLITS_FILE = "splits.json"


def check_dataroot(dataroot: str | Path, version: str) -> Path:
    """Fail with one line when the dataroot, the version folder or a table is missing."""
    root = Path(dataroot).expanduser()
    if not str(dataroot) or not root.is_dir():
        raise UserError(f"dataroot '{dataroot}' is not a directory; pass --dataroot pointing at a nuScenes "
                        f"folder (or write one with `rctad synth --out DIR`)")
    table_dir = root / version
    if not table_dir.is_dir():
        found = sorted(p.name for p in root.iterdir() if (p / "scene.json").is_file())
        hint = f"versions found: {', '.join(found)}" if found else "no version folder with scene.json found"
        raise UserError(f"version '{version}' not found under '{root}' ({hint}); pass --version")
    for table in TABLES:
        if not (table_dir / f"{table}.json").is_file():
            raise UserError(f"table '{table}.json' is missing in '{table_dir}'; the dataset is incomplete: "
                            f"re-extract it or rewrite it with `rctad synth`")
    return root


_SHARED: list[dict] = []   # the open shared_tables() block's loaded object: {key: NuScenes}, at most one


@contextlib.contextmanager
def shared_tables() -> Iterator[None]:
    """Inside the block, `open_nuscenes` hands back the object it last loaded for the same dataroot and
    version while no table file changed (name, size and modification time of each), instead of loading
    the tables again: one scoring reads them three times (protocols, detection, tracking), a grid once
    per condition. One object is kept (real trainval's tables take GBs); nested blocks join the outer
    one; on leaving, it is released. The devkit reads the object only, so every metric is the same."""
    if _SHARED:
        yield
        return
    _SHARED.append({})
    try:
        yield
    finally:
        _SHARED.pop()


def keep_tables_open() -> None:
    """`shared_tables()` for the rest of this process (a worker that only scores)."""
    if not _SHARED:
        _SHARED.append({})


def _table_stamp(table_dir: Path) -> tuple:
    return tuple((t, st.st_size, st.st_mtime_ns) for t in TABLES for st in [os.stat(table_dir / f"{t}.json")])


def open_nuscenes(dataroot: str | Path, version: str):
    """The devkit's `NuScenes` object (imported lazily: ~1.5 s); inside `shared_tables()`, the one
    already loaded for these tables."""
    root = check_dataroot(dataroot, version)
    if not _SHARED:
        return _load_nuscenes(root, version)
    cache = _SHARED[-1]
    key = (str(root.resolve()), version, _table_stamp(root / version))
    if key not in cache:
        cache.clear()
        cache[key] = _load_nuscenes(root, version)
    return cache[key]


def _load_nuscenes(root: Path, version: str):
    from nuscenes.nuscenes import NuScenes
    from rctad.data.schema import check_tables, locate_problem
    table_dir = root / version
    try:
        nusc = NuScenes(version=version, dataroot=str(root), verbose=False)
    except (AssertionError, KeyError, TypeError, AttributeError, IndexError, ValueError) as err:   # JSON errors too
        locate_problem(table_dir, TABLES)   # names the table and record where it can
        raise UserError(f"the devkit could not load '{table_dir}': {err or type(err).__name__}; "
                        f"check that every table and the map PNGs are present") from None
    check_tables({name: getattr(nusc, name) for name in TABLES}, table_dir)
    return nusc


def available_splits(dataroot: str | Path, version: str) -> dict[str, list[str]]:
    """Split name -> scene names: the devkit's splits, overridden by `splits.json` where present."""
    from nuscenes.utils.splits import create_splits_scenes
    splits = dict(create_splits_scenes())
    path = Path(dataroot) / version / SPLITS_FILE
    if path.is_file():
        try:
            custom = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise UserError(f"'{path}' is not valid JSON ({err}); fix or delete it") from None
        if not isinstance(custom, dict) or not all(isinstance(v, list) for v in custom.values()):
            raise UserError(f"'{path}' must map split names to lists of scene names")
        splits.update({str(k): [str(s) for s in v] for k, v in custom.items()})
    return splits


def split_scenes(nusc, dataroot: str | Path, version: str, split: str) -> list[dict[str, Any]]:
    """Scene records of a split, ordered by scene name; every scene must exist in this version."""
    splits = available_splits(dataroot, version)
    if split not in splits:
        raise UserError(f"unknown split '{split}' for {version}; valid: {', '.join(sorted(splits))}")
    by_name = {s["name"]: s for s in nusc.scene}
    names = splits[split]
    missing = [n for n in names if n not in by_name]
    if missing:
        present = [s for s, ns in splits.items() if ns and all(x in by_name for x in ns)]
        raise UserError(f"split '{split}' names {len(missing)} scene(s) absent from {version} (e.g. {missing[0]}); "
                        f"splits that fit this version: {', '.join(sorted(present)) or 'none'}")
    return [by_name[n] for n in sorted(set(names))]


def scene_samples(nusc, scene: dict[str, Any]) -> list[dict[str, Any]]:
    """Key frames of a scene in time order, following the `next` chain."""
    samples, token = [], scene["first_sample_token"]
    while token:
        sample = nusc.get("sample", token)
        samples.append(sample)
        token = sample["next"]
    return samples


def source_signature(dataroot: str | Path, version: str) -> dict[str, list[int]]:
    """Size and mtime (ns) of every table, `splits.json` and map expansion file: the cache key's source part."""
    root = Path(dataroot)
    files = [root / version / f"{t}.json" for t in TABLES] + [root / version / SPLITS_FILE]
    expansion = root / "maps" / "expansion"
    if expansion.is_dir():
        files += sorted(expansion.glob("*.json"))
    sig = {}
    for f in files:
        if f.is_file():
            st = os.stat(f)
            sig[str(f.relative_to(root))] = [int(st.st_size), int(st.st_mtime_ns)]
    return sig
