"""Reading and writing single images for the CLI: clear errors, atomic writes."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from rctad.errors import UserError
from rctad.utils.io import atomic_write_bytes


def read_image(path) -> np.ndarray:
    """The image at `path` as uint8 (H, W, 3) BGR; UserError if it is missing or not decodable."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"image {path} does not exist; pass the path of a PNG or JPEG file")
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise UserError(f"cannot decode {path} as an image; pass a readable PNG or JPEG file")
    return image


def write_image(path, image: np.ndarray) -> Path:
    """Encode by the file extension and write atomically (temp file in the same folder, then rename)."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in (".png", ".jpg", ".jpeg", ".bmp", ".webp"):
        raise UserError(f"output {path} needs an image extension: .png, .jpg, .jpeg, .bmp or .webp")
    if not path.parent.is_dir():
        raise UserError(f"output folder {path.parent} does not exist; create it first")
    ok, data = cv2.imencode(ext, image)
    if not ok:
        raise UserError(f"OpenCV cannot encode {ext} images here; use .png")
    return atomic_write_bytes(path, data.tobytes())
