"""The protocols' part of scoring a predictions folder: read the files a protocol needs (already
checked by `rctad.evaluation.inputs.check_predictions`), then score every named protocol
(metrics.json "protocols" block)."""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

from rctad.data.records import SampleRecord
from rctad.evaluation import inputs
from rctad.evaluation.protocols import evaluate_protocols


def score_protocols(pred_dir: Path, records: Sequence[SampleRecord], dataroot, version: str,
                    names: Sequence[str]) -> dict:
    """The protocols block. A file that is absent is not scored."""
    from rctad.evaluation.predictions import read_jsonl, read_motion
    plans = motion_preds = None
    if (pred_dir / "planning.jsonl").is_file():
        plans = inputs.plan_entries(read_jsonl(pred_dir / "planning.jsonl"))
    if (pred_dir / "motion.jsonl").is_file():
        motion_preds = read_motion(pred_dir / "motion.jsonl")
    return evaluate_protocols(names, records, dataroot, version, plans, motion_preds)
