"""The one door through which prediction files come in: `check_predictions` checks every file of a
predictions folder against its schema (named by the task table, rctad/evaluation/tasks.py: those of
rctad.schemas.predictions, and rctad.schemas.segmentation for the archive) before anything is scored
(`rctad score` on another system's outputs, and `rctad eval` on its own).

Each problem is refused with one line naming the file, the line and the field (rctad.errors.UserError):
wrong types (a JSON `true` is not a number), shapes and horizons (exactly 6 plan waypoints, 12 motion
steps), NaN or infinite numbers, values out of range (commands, sizes, scores), unknown classes or
frames, a box filed under another sample's token, a token that is not a sample of the split, a token
given twice, a file with no rows, and samples of the split without a row (unless `allow_missing`,
which counts them instead).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from rctad.errors import UserError
from rctad.evaluation import tasks
from rctad.evaluation.protocols.driver import PlanEntry
from rctad.schemas import jsonl_rows, loads, read_text, validate
from rctad.schemas.segmentation import read_archive

FIX = "rewrite the predictions (docs/interfaces.md §3)"


@dataclass
class InputReport:
    """How many samples of the split each scored file covers (metrics.json "inputs")."""

    missing: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"missing_samples": dict(self.missing)}


def check_tokens(path: Path, tokens: Iterable[str], split_tokens: Sequence[str], allow_missing: bool,
                 report: InputReport) -> None:
    """Duplicate / unknown / missing sample tokens of one file (duplicates: pass the list of rows' tokens)."""
    seen, known = set(), set(split_tokens)
    for t in tokens:
        if t in seen:
            raise UserError(f"{path}: sample {t} appears twice; keep one row per sample")
        if t not in known:
            raise UserError(f"{path}: sample {t} is not in the split being scored; score the split the "
                            f"predictions were made on (--split / --version) or drop the row")
        seen.add(t)
    missing = len(known - seen)
    if missing and not allow_missing:
        raise UserError(f"{path}: {missing} of {len(known)} samples of the split have no row; add them, or pass "
                        f"--allow-missing to score the others (the count is reported)")
    report.missing[path.name] = missing


def check_rows(path: Path, model) -> list[dict]:
    """A JSON-lines file's rows, each checked against its schema `model`; a file without rows is refused."""
    rows = []
    for n, row in jsonl_rows(path, FIX):
        validate(model, row, path, n, FIX)
        rows.append(row)
    if not rows:
        raise UserError(f"{path} holds no rows; write one row per sample, or delete the file to leave its task unscored")
    return rows


def check_submission(path: Path, model) -> dict:
    """A devkit submission (detection.json / tracking.json) checked against its schema `model`."""
    data = loads(read_text(path, FIX), path, None, FIX)
    if not isinstance(data, dict) or not isinstance(data.get("results"), dict):
        raise UserError(f"{path} is not a devkit submission (needs a 'results' mapping of sample tokens)")
    validate(model, data, path, None, "write a devkit submission (nuscenes-devkit eval README)")
    return data


def _tokens(path: Path, schema) -> list[str]:
    """The sample tokens of one prediction file, checked against its schema on the way."""
    if path.suffix == ".jsonl":
        return [r["sample_token"] for r in check_rows(path, schema)]
    if path.suffix == ".npz":
        return list(read_archive(path)[0])
    return list(check_submission(path, schema)["results"])


CHECK_ORDER = (".jsonl", ".npz", ".json")   # row files, archives, devkit submissions: inputs.missing_samples' order


def check_predictions(pred_dir: Path, split_tokens: Sequence[str], allow_missing: bool) -> InputReport:
    """Every file of the task table (rctad/evaluation/tasks.py) present in `pred_dir` against its schema,
    then its tokens against the split; by kind (`CHECK_ORDER`), the table's order within a kind."""
    report = InputReport()
    for kind in CHECK_ORDER:
        for task in tasks.TASKS:
            for f in task.files:
                path = pred_dir / f.name
                if path.suffix == kind and path.is_file():
                    check_tokens(path, _tokens(path, f.schema), split_tokens, allow_missing, report)
    return report


def plan_entries(rows: list[dict]) -> dict[str, PlanEntry]:
    """Checked planning.jsonl rows -> token -> PlanEntry (plan (6, 2) and its frame)."""
    return {row["sample_token"]: PlanEntry(np.asarray(row["plan"], dtype=np.float64), row.get("frame", "ego"))
            for row in rows}
