"""A shipped model's card (rctad/weights/NAME.json, written by benchmarks/ship_model.py): the fields
the code reads before it trusts the weights. `weights` is a file name inside the card's folder (no
path), `sha256` 64 hex digits, `data` a mapping; the card's own name matches its file."""
from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

from rctad.errors import UserError
from rctad.schemas import loads, read_text, validate

FIX = "reinstall the package (or re-card the model with benchmarks/ship_model.py)"


class Card(BaseModel):
    model_config = ConfigDict(extra="allow", strict=True)
    name: Annotated[str, Field(min_length=1)]
    weights: Annotated[str, Field(pattern=r"^[^/\\]+$")]
    sha256: Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]
    code_version: Annotated[str, Field(min_length=1)]
    data: dict[str, Any]
    probe: dict[str, Any] = {}
    inference: dict[str, Any] = {}
    metrics: dict[str, Any] = {}


def read_card_json(path: Path) -> dict[str, Any]:
    """The card's JSON, checked (module docstring)."""
    data = loads(read_text(path, FIX), path, None, FIX)
    if not isinstance(data, dict):
        raise UserError(f"model card '{path}' is not a JSON object; {FIX}")
    card = validate(Card, data, path, None, FIX)
    if card.name != Path(path).stem:
        raise UserError(f"model card '{path}' names model '{card.name}', not '{Path(path).stem}'; {FIX}")
    return data
