"""The one atomic-write helper: plain open() file modes, nothing half-written, no temp file left."""
from __future__ import annotations

import os

import numpy as np
import pytest

from rctad.utils.io import FILE_MODE, atomic_path, atomic_write_text


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _mode(path) -> int:
    return path.stat().st_mode & 0o777


def test_file_mode_is_what_open_gives(tmp_path):
    with open(tmp_path / "plain", "w"):
        pass
    assert FILE_MODE == 0o666 & ~_umask() == _mode(tmp_path / "plain")
    assert _mode(atomic_write_text(tmp_path / "a.txt", "x")) == FILE_MODE


def test_failed_write_leaves_neither_target_nor_temp(tmp_path):
    atomic_write_text(tmp_path / "keep.txt", "old")
    with pytest.raises(RuntimeError):
        with atomic_path(tmp_path / "keep.txt") as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed")
    assert (tmp_path / "keep.txt").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.txt"]


def test_image_writers_use_it(tmp_path):
    """`rctad corrupt --out` (corruptions.io) and the report's camera figure (cv2 by extension)."""
    from rctad.corruptions.io import write_image
    from rctad.reports.fig_cameras import save_png
    img = np.zeros((4, 6, 3), np.uint8)
    for path in (write_image(tmp_path / "c.png", img), save_png(img, tmp_path / "f.png")):
        assert _mode(path) == FILE_MODE and path.read_bytes()[:4] == b"\x89PNG"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.png", "f.png"]
