"""Decoded camera images kept in memory across the evaluations of one process.

A demo, a corruption grid or an ablation evaluates the same val frames many times; decoding six
1600 x 900 JPEGs per frame took about as much CPU as the model itself (py-spy of `rctad eval`: 45 % of
the samples in the decode threads). The cache holds each image at the network size, before any
corruption (corruptions return new arrays; the cached ones are read-only, so an in-place change fails
loudly instead of leaking into the next condition). The key is the file's path, size and mtime and the
output size, so a rewritten file is decoded again. Least recently used images go first beyond
`max_bytes` (default 1 GiB, `RCTAD_IMAGE_CACHE_MB` to change it, 0 to switch it off).
"""
from __future__ import annotations

import os
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Callable

import numpy as np

DEFAULT_MB = 1024


class DecodedImageCache:
    def __init__(self, max_bytes: int):
        self.max_bytes = int(max_bytes)
        self._items: OrderedDict[tuple, np.ndarray] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()
        self.hits = self.misses = 0

    def get(self, path: Path, size_key: tuple, load: Callable[[], np.ndarray]) -> np.ndarray:
        """The image `load()` gives for `path` at `size_key`, decoded once while it stays cached."""
        if self.max_bytes <= 0:
            return load()
        try:
            st = os.stat(path)
        except OSError:
            return load()   # the loader names a missing or unreadable file
        key = (str(path), st.st_size, st.st_mtime_ns, size_key)
        with self._lock:
            img = self._items.get(key)
            if img is not None:
                self._items.move_to_end(key)
                self.hits += 1
                return img
        img = load()
        img.flags.writeable = False
        with self._lock:
            self.misses += 1
            if key not in self._items and img.nbytes <= self.max_bytes:
                self._items[key] = img
                self._bytes += img.nbytes
                while self._bytes > self.max_bytes:
                    _, old = self._items.popitem(last=False)
                    self._bytes -= old.nbytes
        return img


def _default_bytes() -> int:
    try:
        return int(float(os.environ.get("RCTAD_IMAGE_CACHE_MB", DEFAULT_MB)) * 2**20)
    except ValueError:
        return DEFAULT_MB * 2**20


IMAGES = DecodedImageCache(_default_bytes())   # the process's one cache
