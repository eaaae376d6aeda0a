"""Scoring a run's prediction files (docs/interfaces.md §3): `score_predictions` recomputes every
metric from the files alone (the engine of `rctad score`, and of `rctad eval`, which scores what it
wrote). Other systems' outputs in the same format are scored the same way. Which file each task reads,
with which reader and scorer: the task table (`tasks.py`); the files' format, writers and readers:
`predictions.py`; the protocols' part of the scoring: `protocols/scoring.py`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

from rctad.data.records import SampleRecord
from rctad.errors import UserError
from rctad.evaluation import planning, tasks
from rctad.evaluation.predictions import read_ego_plans


def score_predictions(pred_dir: str | Path, records: Sequence[SampleRecord], dataroot: str | Path, version: str,
                      split: str, *, planning_protocol: str = planning.PROTOCOL_AVERAGED,
                      ego_status_input: bool = False, protocols: Sequence[str] = ("vad",),
                      allow_missing: bool = True, subset: str | None = None) -> dict:
    """Every metric of the run from its prediction files; a task whose file is absent gets None.
    `protocols` (rctad.evaluation.protocols) are scored side by side into the "protocols" block; the
    files are checked first (rctad.evaluation.inputs), samples without a row refused unless `allow_missing`.
    `subset` (rctad.evaluation.subsets: hard, event:NAME) adds a "subset" block: planning on those frames."""
    d = Path(pred_dir)
    if not d.is_dir():
        raise UserError(f"predictions folder '{d}' does not exist; pass a run's predictions/ directory")
    files = tasks.files()
    if not any((d / f).is_file() for f in files):
        raise UserError(f"'{d}' holds none of {', '.join(files)}; pass a run's predictions/ directory")
    records = list(records)
    root = str(dataroot)
    from rctad.data.nusc import shared_tables
    from rctad.evaluation.inputs import check_predictions
    from rctad.evaluation.protocols.scoring import score_protocols
    checked = check_predictions(d, [r.token for r in records], allow_missing)   # every file, before any scoring
    ctx = tasks.ScoringContext(d, records, root, version, split, planning_protocol, ego_status_input)
    with shared_tables():   # the protocols, detection and tracking read the same tables
        named = score_protocols(d, records, root, version, protocols)
        blocks = {task.name: task.score_folder(ctx) for task in tasks.TASKS}
    out = {**blocks, "protocols": named, "inputs": checked.to_dict()}
    if subset not in (None, "", "all"):
        from rctad.evaluation.subsets import subset_block
        plans = (read_ego_plans(d / "planning.jsonl") if (d / "planning.jsonl").is_file() else None) or {}
        out["subset"] = subset_block(subset, records, plans, root, version, planning_protocol)
        if out["subset"] and plans and "pdm-open" in protocols:
            out["subset"]["pdm-open"] = _pdm_on_subset(subset, records, plans, root, version)
    return out


def _pdm_on_subset(subset: str, records, plans: dict, root: str, version: str) -> dict:
    """pdm-open (rctad.evaluation.protocols.pdm_open) on the subset's frames only."""
    from rctad.evaluation.protocols import pdm_open
    from rctad.evaluation.protocols.driver import PlanEntry
    from rctad.evaluation.protocols.scene import load_scenes
    from rctad.evaluation.subsets import frame_subset
    tokens = frame_subset(subset, records, root, version)
    return pdm_open.evaluate(records, load_scenes(records, root, version), {t: PlanEntry(p) for t, p in plans.items()},
                             root, tokens=tokens)
