"""The protocols' part of scoring a predictions folder: read and check the files a protocol needs,
then score every named protocol (metrics.json "protocols" and "inputs" blocks)."""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

from rctad.data.records import SampleRecord
from rctad.evaluation import inputs
from rctad.evaluation.protocols import evaluate_protocols


def score_protocols(pred_dir: Path, records: Sequence[SampleRecord], dataroot, version: str,
                    names: Sequence[str], allow_missing: bool = True) -> tuple[dict, dict]:
    """(protocols block, inputs block). A file that is absent or has no rows is not scored."""
    from rctad.evaluation.predictions import read_json, read_jsonl, read_motion, read_segmentation
    split_tokens = [r.token for r in records]
    report = inputs.InputReport()

    def rows_of(name: str) -> list[dict] | None:
        """A jsonl file's rows with their tokens checked; None when absent or empty."""
        rows = read_jsonl(pred_dir / name) if (pred_dir / name).is_file() else []
        if not rows:
            return None
        inputs.check_tokens(pred_dir / name, [r.get("sample_token") for r in rows], split_tokens, allow_missing, report)
        return rows

    plans = motion_preds = None
    if (rows := rows_of("planning.jsonl")) is not None:
        plans = inputs.plan_entries(pred_dir / "planning.jsonl", rows)
    if (rows := rows_of("motion.jsonl")) is not None:
        inputs.check_motion_rows(pred_dir / "motion.jsonl", rows)
        motion_preds = read_motion(pred_dir / "motion.jsonl")
    if (rows := rows_of("mapping.jsonl")) is not None:
        inputs.check_mapping_rows(pred_dir / "mapping.jsonl", rows)
    if (pred_dir / "segmentation.npz").is_file():
        tokens = read_segmentation(pred_dir / "segmentation.npz")[0]
        inputs.check_tokens(pred_dir / "segmentation.npz", tokens, split_tokens, allow_missing, report)
    for name in ("detection.json", "tracking.json"):
        if (pred_dir / name).is_file():
            inputs.check_tokens(pred_dir / name, list(read_json(pred_dir / name)["results"]), split_tokens,
                                allow_missing, report)
    return evaluate_protocols(names, records, dataroot, version, plans, motion_preds), report.to_dict()
