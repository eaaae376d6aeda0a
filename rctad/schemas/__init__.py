"""Schemas of the files that come from elsewhere, each checked once where it is read, before any
scoring or model work (docs/guarantees.md lists them):

- `predictions`: the files of a predictions folder that `rctad score` reads (planning, motion,
  mapping rows; detection and tracking submissions as the nuScenes devkit defines them;
  segmentation.npz);
- `manifest`: the `manifest.csv` of a nuScenes-C-layout level folder;
- `card`: a shipped model's card (NAME.json).

The row models are pydantic v2 models in strict mode (a JSON `true` is not a number, a string is not a
score); this module turns the first validation error into one line naming file, line and field.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Iterator, TypeVar

from pydantic import BaseModel, ValidationError

from rctad.errors import UserError

M = TypeVar("M", bound=BaseModel)


def where(path: Path, line: int | None) -> str:
    return f"{path}:{line}" if line is not None else str(path)


def field_name(loc: tuple) -> str:
    """pydantic's error location as a field path: ('agents', 0, 'trajectories', 2) -> agents[0].trajectories[2]."""
    out = ""
    for part in loc:
        if isinstance(part, str) and ("[" in part or part in _UNION_TAGS):
            continue   # the member of a union pydantic tried (e.g. "literal['a','b']", "int")
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(the row)"


_UNION_TAGS = {"int", "float", "str", "bool", "list", "dict"}


def validate(model: type[M], obj: Any, path: Path, line: int | None, fix: str) -> M:
    """`model` checked against `obj`; the first error as one UserError naming file, line and field."""
    try:
        return model.model_validate(obj)
    except ValidationError as err:
        first = err.errors(include_url=False)[0]
        got = first.get("input")
        shown = "" if isinstance(got, (dict, list)) else f" (got {json.dumps(got) if _jsonable(got) else repr(got)})"
        raise UserError(f"{where(path, line)}: field {field_name(first['loc'])}: {first['msg'].replace(' after validation', '')}{shown}; {fix}") from None


def _jsonable(x: Any) -> bool:
    try:
        json.dumps(x, allow_nan=True)
    except (TypeError, ValueError):
        return False
    return True


def read_text(path: Path, fix: str) -> str:
    """A file's text as UTF-8, refused in one line when it cannot be read or decoded."""
    try:
        return Path(path).read_bytes().decode("utf-8")
    except UnicodeDecodeError as err:
        raise UserError(f"{path}: byte {err.start} is not UTF-8 text; {fix}") from None
    except OSError as err:
        raise UserError(f"{path} cannot be read ({err.strerror or err}); {fix}") from None


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict:
    """json object hook: a key given twice is refused (json.loads would keep the last silently)."""
    out: dict = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"key {key!r} appears twice in one object")
        out[key] = value
    return out


def loads(text: str, path: Path, line: int | None, fix: str) -> Any:
    """One JSON document, duplicate keys refused; one line naming file and line otherwise."""
    try:
        return json.loads(text, object_pairs_hook=_unique_keys)
    except (json.JSONDecodeError, ValueError, RecursionError) as err:
        raise UserError(f"{where(path, line)} is not valid JSON ({err}); {fix}") from None


def jsonl_rows(path: Path, fix: str) -> Iterator[tuple[int, Any]]:
    """(line number, parsed value) of every non-blank line of a JSON-lines file."""
    for n, line in enumerate(read_text(path, fix).splitlines(), 1):
        if line.strip():
            yield n, loads(line, path, n, fix)
