"""Schema checks of a dataroot's 13 nuScenes tables, each problem named with its table file and record.

What is checked (the fields rctad and the devkit read; the nuScenes schema, nuscenes-devkit
`docs/schema_nuscenes.md`): every table is a list of objects; every record has its required keys;
every foreign token resolves (`prev` / `next` may be empty); poses, sizes and intrinsics are finite
numbers of the right length. `check_tables` runs on the devkit's loaded tables (no second read of the
JSON); `locate_problem` reads the JSON files itself, for when the devkit could not load them at all.
Cost on v1.0-trainval: a few seconds beside the devkit's own load, and only where the record cache
misses (rctad.data.cache).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from rctad.errors import UserError

# table -> its required keys (token first)
REQUIRED: dict[str, tuple[str, ...]] = {
    "category": ("token", "name"),
    "attribute": ("token", "name"),
    "visibility": ("token", "level"),
    "instance": ("token", "category_token", "first_annotation_token", "last_annotation_token"),
    "sensor": ("token", "channel", "modality"),
    "calibrated_sensor": ("token", "sensor_token", "translation", "rotation", "camera_intrinsic"),
    "ego_pose": ("token", "timestamp", "translation", "rotation"),
    "log": ("token", "location"),
    "scene": ("token", "name", "log_token", "first_sample_token", "last_sample_token"),
    "sample": ("token", "timestamp", "scene_token", "prev", "next"),
    "sample_data": ("token", "sample_token", "ego_pose_token", "calibrated_sensor_token", "timestamp",
                    "filename", "is_key_frame", "prev", "next"),
    "sample_annotation": ("token", "sample_token", "instance_token", "attribute_tokens", "visibility_token",
                          "translation", "size", "rotation", "prev", "next"),
    "map": ("token", "log_tokens", "filename"),
}
# (table, key) -> the table its token (or list of tokens) must name; "" allowed where `optional`
FOREIGN: tuple[tuple[str, str, str, bool], ...] = (
    ("instance", "category_token", "category", False),
    ("instance", "first_annotation_token", "sample_annotation", False),
    ("instance", "last_annotation_token", "sample_annotation", False),
    ("calibrated_sensor", "sensor_token", "sensor", False),
    ("scene", "log_token", "log", False),
    ("scene", "first_sample_token", "sample", False),
    ("scene", "last_sample_token", "sample", False),
    ("sample", "scene_token", "scene", False),
    ("sample", "prev", "sample", True),
    ("sample", "next", "sample", True),
    ("sample_data", "sample_token", "sample", False),
    ("sample_data", "ego_pose_token", "ego_pose", False),
    ("sample_data", "calibrated_sensor_token", "calibrated_sensor", False),
    ("sample_data", "prev", "sample_data", True),
    ("sample_data", "next", "sample_data", True),
    ("sample_annotation", "sample_token", "sample", False),
    ("sample_annotation", "instance_token", "instance", False),
    ("sample_annotation", "visibility_token", "visibility", True),
    ("sample_annotation", "attribute_tokens", "attribute", False),
    ("sample_annotation", "prev", "sample_annotation", True),
    ("sample_annotation", "next", "sample_annotation", True),
    ("map", "log_tokens", "log", False),
)
# (table, key) -> number of values; the values must be finite
VECTORS: tuple[tuple[str, str, int], ...] = (
    ("ego_pose", "translation", 3), ("ego_pose", "rotation", 4),
    ("calibrated_sensor", "translation", 3), ("calibrated_sensor", "rotation", 4),
    ("sample_annotation", "translation", 3), ("sample_annotation", "size", 3),
    ("sample_annotation", "rotation", 4),
)
FIX = "the dataset is damaged: re-extract it, or rewrite it with `rctad synth`"


def _bad(table_dir: Path, table: str, index: int, record, what: str) -> UserError:
    token = record.get("token", "?") if isinstance(record, dict) else "?"
    return UserError(f"{table_dir / (table + '.json')}: record {index} (token {token}) {what}; {FIX}")


def check_tables(tables: Mapping[str, Sequence], table_dir: Path) -> None:
    """Raise one UserError for the first problem found in `tables` (table name -> list of records)."""
    for table, keys in REQUIRED.items():
        _check_records(tables[table], table, keys, table_dir)
    tokens = {table: {r["token"] for r in tables[table]} for table in REQUIRED}
    for table, key, target, optional in FOREIGN:
        _check_foreign(tables[table], table, key, tokens[target], target, optional, table_dir)
    for table, key, n in VECTORS:
        _check_vectors(tables[table], table, key, n, table_dir)
    _check_intrinsics(tables["calibrated_sensor"], table_dir)


def _check_records(records, table: str, keys: tuple[str, ...], table_dir: Path) -> None:
    if not isinstance(records, list):
        raise UserError(f"{table_dir / (table + '.json')} must hold a JSON list of records, "
                        f"found a {type(records).__name__}; {FIX}")
    for i, r in enumerate(records):
        if not isinstance(r, dict):
            raise _bad(table_dir, table, i, r, f"is a {type(r).__name__}, not an object")
        missing = [k for k in keys if k not in r]
        if missing:
            raise _bad(table_dir, table, i, r, f"lacks {', '.join(map(repr, missing))}")
        if not isinstance(r["token"], str):
            raise _bad(table_dir, table, i, r, "has a token that is not a string")


def _check_foreign(records, table, key, known: set, target: str, optional: bool, table_dir: Path) -> None:
    def dangling(value) -> bool:
        if isinstance(value, list):
            return any(dangling(v) for v in value)
        if optional and value == "":
            return False
        return not isinstance(value, str) or value not in known
    for i, r in enumerate(records):
        if dangling(r[key]):
            raise _bad(table_dir, table, i, r, f"names {key} {r[key]!r}, which is no record of {target}.json")


def _check_vectors(records, table: str, key: str, n: int, table_dir: Path) -> None:
    try:
        values = np.asarray([r[key] for r in records], dtype=np.float64).reshape(len(records), -1)
        ok = values.shape[1] == n and bool(np.isfinite(values).all())
    except (TypeError, ValueError):
        ok = False
    if ok or not records:
        return
    for i, r in enumerate(records):   # the slow path names the record
        if not _finite_vector(r[key], n):
            raise _bad(table_dir, table, i, r, f"has {key} {r[key]!r}; it must be {n} finite numbers")


def _finite_vector(value, n: int) -> bool:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return False
    return a.shape == (n,) and bool(np.isfinite(a).all())


def _check_intrinsics(records, table_dir: Path) -> None:
    """camera_intrinsic: [] for sensors that are not cameras, else 3 x 3 finite numbers."""
    for i, r in enumerate(records):
        k = r["camera_intrinsic"]
        if isinstance(k, list) and not k:
            continue
        try:
            a = np.asarray(k, dtype=np.float64)
        except (TypeError, ValueError):
            a = np.zeros(0)
        if a.shape != (3, 3) or not np.isfinite(a).all():
            raise _bad(table_dir, "calibrated_sensor", i, r, f"has camera_intrinsic {k!r}; it must be [] "
                       f"(not a camera) or 3 x 3 finite numbers")


def locate_problem(table_dir: Path, names: Sequence[str]) -> None:
    """Read the tables' JSON here and raise the first problem `check_tables` finds (used when the devkit
    itself failed on them); returns quietly when it finds none."""
    tables = {}
    for name in names:
        try:
            tables[name] = json.loads((table_dir / f"{name}.json").read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise UserError(f"{table_dir / (name + '.json')} is not valid JSON ({err}); {FIX}") from None
    check_tables(tables, table_dir)

