"""A contact sheet: one image under every type (rows) and severity (columns), labelled."""
from __future__ import annotations

from typing import Optional, Sequence

import cv2
import numpy as np

from .base import SEVERITIES, check_image
from .registry import corrupt, resolve

_FONT = cv2.FONT_HERSHEY_SIMPLEX
_BACKGROUND = (32, 32, 32)
_INK = (235, 235, 235)


def _label(canvas: np.ndarray, text: str, x: int, y: int, scale: float) -> None:
    cv2.putText(canvas, text, (x, y), _FONT, scale, _INK, 1, cv2.LINE_AA)


def contact_sheet(image: np.ndarray, types: Optional[Sequence[str] | str] = None,
                  severities: Sequence[int] = SEVERITIES, seed: int = 0, tile_width: int = 240,
                  previous: Optional[np.ndarray] = None) -> np.ndarray:
    """Grid of `image` corrupted at full resolution, tiles downscaled to `tile_width` px.

    Rows: the clean image's type list (`types`: names, a family, 'all' or None = all), one row per
    type; columns: 'clean' then each severity. `previous` is handed to `stuck` (without it that
    row shows the image unchanged). Returns a uint8 BGR image.
    """
    check_image(image)
    names = resolve("all" if types is None else (types if isinstance(types, str) else ",".join(types)))
    h, w = image.shape[:2]
    tw, th = tile_width, max(1, round(tile_width * h / w))
    gutter, header, pad = 150, 26, 4
    cols = 1 + len(severities)
    sheet = np.full((header + len(names) * (th + pad), gutter + cols * (tw + pad), 3), _BACKGROUND, np.uint8)
    def tile(img):  # (th, tw, 3)
        return cv2.resize(img, (tw, th), interpolation=cv2.INTER_AREA)
    for c, title in enumerate(["clean"] + [f"severity {s}" for s in severities]):
        _label(sheet, title, gutter + c * (tw + pad) + 4, header - 8, 0.5)
    clean = tile(image)
    for r, name in enumerate(names):
        y = header + r * (th + pad)
        _label(sheet, name, 6, y + th // 2 + 5, 0.5)
        sheet[y:y + th, gutter:gutter + tw] = clean
        for c, s in enumerate(severities, start=1):
            x = gutter + c * (tw + pad)
            sheet[y:y + th, x:x + tw] = tile(corrupt(image, name, s, seed=seed, previous=previous))
    return sheet
