"""`manifest.csv` of a nuScenes-C-layout level folder (written by `rctad corrupt export`,
corruptions/export.py MANIFEST_COLUMNS): UTF-8 CSV with a header; every row names a sample token, one
of the six cameras and whether that image is corrupted ("0" / "1"), each (sample, camera) once."""
from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from rctad.config import CAMERAS
from rctad.errors import UserError
from rctad.schemas import read_text, validate

REQUIRED = ("sample_token", "camera", "corrupted")
FIX = "re-export the folder with `rctad corrupt export` (or write manifest.csv with these columns)"


class ManifestRow(BaseModel):
    model_config = ConfigDict(extra="allow", strict=True)
    sample_token: Annotated[str, Field(min_length=1)]
    camera: Literal[CAMERAS]
    corrupted: Literal["0", "1"]


def read_manifest(folder: Path) -> dict[tuple[str, str], bool]:
    """(sample_token, camera) -> corrupted, every row checked (module docstring)."""
    path = Path(folder) / "manifest.csv"
    reader = csv.DictReader(io.StringIO(read_text(path, FIX), newline=""))
    try:
        header = reader.fieldnames or []
    except csv.Error as err:
        raise UserError(f"{path} is not CSV ({err}); {FIX}") from None
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise UserError(f"{path} lacks the column(s) {', '.join(missing)} (header: {','.join(header) or 'none'}); {FIX}")
    flags: dict[tuple[str, str], bool] = {}
    try:
        for row in reader:
            line = reader.line_num
            if None in row or any(v is None for v in row.values()):
                given = sum(k is not None and v is not None for k, v in row.items()) + len(row.get(None) or [])
                raise UserError(f"{path}:{line}: the row has {given} fields for {len(header)} columns; {FIX}")
            r = validate(ManifestRow, row, path, line, FIX)
            key = (r.sample_token, r.camera)
            if key in flags:
                raise UserError(f"{path}:{line}: sample {r.sample_token} camera {r.camera} appears twice; {FIX}")
            flags[key] = r.corrupted == "1"
    except csv.Error as err:
        raise UserError(f"{path}:{reader.line_num} is not CSV ({err}); {FIX}") from None
    return flags
