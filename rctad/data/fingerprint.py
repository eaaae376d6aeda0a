"""Fingerprint of a nuScenes-format dataroot: one sha256 over its files' names and bytes.

Two scopes: `tables` (the version folder's JSON tables and the map files: cheap on real nuScenes) and
`all` (also every file under samples/ and sweeps/: the images and lidar points, about 0.5 GB for the
embedded synthetic set). The hash covers each file's path relative to the dataroot and its sha256, in
sorted order; the toolkit's own cache (`.rctad_cache`), hidden files and the synthetic set's marker
(`rctad_synth.json`, which records the writing time) are left out, so the same bytes on any machine give
the same fingerprint.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

SKIPPED_NAMES = {"rctad_synth.json"}
DATA_FOLDERS = ("samples", "sweeps")


def _files(root: Path, version: str, scope: str) -> list[Path]:
    folders = [root / version, root / "maps"] + ([root / f for f in DATA_FOLDERS] if scope == "all" else [])
    found = []
    for folder in folders:
        if folder.is_dir():
            found += [p for p in folder.rglob("*") if p.is_file() and not _skipped(p.relative_to(root))]
    return sorted(found, key=lambda p: p.relative_to(root).as_posix())


def _skipped(rel: Path) -> bool:
    return rel.name in SKIPPED_NAMES or any(part.startswith(".") for part in rel.parts)


def _file_digest(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(1 << 20):
            digest.update(block)
    return digest.hexdigest()


def dataroot_fingerprint(root: str | Path, version: str, scope: str = "all") -> dict:
    """-> {"scope", "files", "sha256"} of the dataroot's `version` tables, maps and (scope "all") data files."""
    if scope not in ("tables", "all"):
        raise ValueError(f"fingerprint scope must be 'tables' or 'all', got {scope!r}")
    root = Path(root)
    files = _files(root, version, scope)
    digest = hashlib.sha256()
    for path in files:
        digest.update(f"{path.relative_to(root).as_posix()}\0{_file_digest(path)}\n".encode())
    return {"scope": scope, "files": len(files), "sha256": digest.hexdigest()}
