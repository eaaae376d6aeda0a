"""The decoded-image cache: decode once, the same pixels, a rewritten file decoded again, bounded."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import HANDMADE_VERSION as V

from rctad.config import DataConfig
from rctad.data.build import load_records
from rctad.data.frames import FrameDataset
from rctad.data.image_cache import IMAGES, DecodedImageCache


def test_decodes_once_reloads_a_rewritten_file_and_stays_within_its_bound(tmp_path):
    path = tmp_path / "a.jpg"
    path.write_bytes(b"x")
    calls = []

    def load(value=1):
        calls.append(value)
        return np.full((10, 10, 3), value, np.uint8)   # 300 bytes
    cache = DecodedImageCache(max_bytes=700)
    first = cache.get(path, (10, 10), load)
    assert cache.get(path, (10, 10), load) is first and calls == [1]
    with pytest.raises(ValueError):
        first[0, 0, 0] = 9   # read-only: an in-place corruption cannot leak into the next condition
    path.write_bytes(b"yy")   # another size (and mtime): decoded again
    cache.get(path, (10, 10), lambda: load(2))
    assert calls == [1, 2]
    for i in range(3):
        other = tmp_path / f"o{i}.jpg"
        other.write_bytes(b"z")
        cache.get(other, (10, 10), load)
    assert cache._bytes <= 700 and len(cache._items) == 2
    off = DecodedImageCache(0)
    off.get(path, (10, 10), load), off.get(path, (10, 10), load)
    assert len(calls) == 7 and not off._items


def test_cached_frames_are_the_decoded_frames(handmade_dataroot, monkeypatch):
    records = load_records(handmade_dataroot, V, "hand_val", DataConfig())[:2]
    monkeypatch.setattr(IMAGES, "max_bytes", 0)
    plain = [FrameDataset(records, handmade_dataroot, (32, 64)).images(r) for r in records]
    monkeypatch.setattr(IMAGES, "max_bytes", 2**26)
    hits = IMAGES.hits
    ds = FrameDataset(records, handmade_dataroot, (32, 64))
    for _ in range(2):
        cached = [ds.images(r) for r in records]
        assert all(np.array_equal(a, b) for x, y in zip(plain, cached) for a, b in zip(x, y))
    assert IMAGES.hits - hits >= 6 * len(records)
