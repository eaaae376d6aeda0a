"""Scoring a run's prediction files (docs/interfaces.md §3): `score_predictions` recomputes every
metric from the files alone (the engine of `rctad score`, and of `rctad eval`, which scores what it
wrote). Other systems' outputs in the same format are scored the same way. The files' format, its
writers and readers are `predictions.py`; the protocols' part of the scoring is `protocols/scoring.py`.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from rctad.data.records import SampleRecord
from rctad.errors import UserError
from rctad.evaluation import detection, mapping, motion, planning, segmentation, tracking
from rctad.evaluation.predictions import (FILES, read_json, read_jsonl, read_mapping, read_motion, read_plans,
                                          read_segmentation)
from rctad.geometry import BevGrid


def _ego_plans(d: Path, has) -> bool:
    """The ego-frame "planning" block needs ego-frame plans: a file with lidar-frame rows is scored by the
    lidar-frame protocols only."""
    return has("planning.jsonl") and all(r.get("frame", "ego") == "ego" for r in read_jsonl(d / "planning.jsonl"))


def score_segmentation(path: Path, records: Sequence[SampleRecord]) -> dict | None:
    tokens, pred, grid = read_segmentation(path)
    index = {t: i for i, t in enumerate(tokens)}
    bev = None if math.isnan(grid[0]) else BevGrid(float(grid[0]), (int(grid[1]), int(grid[2])))
    acc = segmentation.SegmentationAccumulator(grid=bev)
    for r in records:
        if r.seg is None or r.token not in index:
            continue
        p = pred[index[r.token]]
        if p.shape != np.shape(r.seg):
            raise UserError(f"{path}: masks of sample {r.token} are {p.shape}, the GT grid is {np.shape(r.seg)}; "
                            f"score with the preset whose data.bev_hw made the predictions")
        acc.add(p, r.seg)
    if acc.num_samples == 0:
        return None
    g = segmentation.grid_dict(bev) if bev is not None else {
        "range_m": None, "hw": [int(grid[1]), int(grid[2])], "frame": "ego, row +x forward, column +y left"}
    return acc.result(g).to_dict()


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
    if not any((d / f).is_file() for f in FILES):
        raise UserError(f"'{d}' holds none of {', '.join(FILES)}; pass a run's predictions/ directory")
    records = list(records)
    has = lambda name: (d / name).is_file()  # noqa: E731
    root = str(dataroot)
    from rctad.data.nusc import shared_tables
    from rctad.evaluation.inputs import check_predictions
    from rctad.evaluation.protocols.scoring import score_protocols
    checked = check_predictions(d, [r.token for r in records], allow_missing)   # every file, before any scoring
    with shared_tables():   # the protocols, detection and tracking read the same tables
        named = score_protocols(d, records, root, version, protocols)
        blocks = _task_blocks(d, has, records, root, version, split, planning_protocol, ego_status_input)
    out = {**blocks, "protocols": named, "inputs": checked.to_dict()}
    if subset not in (None, "", "all"):
        from rctad.evaluation.subsets import subset_block
        plans = read_plans(d / "planning.jsonl") if _ego_plans(d, has) else {}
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


def _task_blocks(d: Path, has, records, root: str, version: str, split: str, planning_protocol: str,
                 ego_status_input: bool) -> dict:
    return {
        "detection": detection.evaluate_detection(read_json(d / "detection.json"), root, version, split).to_dict()
        if has("detection.json") else None,
        "tracking": tracking.evaluate_tracking(read_json(d / "tracking.json"), root, version, split).to_dict()
        if has("tracking.json") else None,
        "planning": planning.evaluate_planning(records, read_plans(d / "planning.jsonl"), planning_protocol,
                                               ego_status_input).to_dict() if _ego_plans(d, has) else None,
        "motion": motion.evaluate_motion(records, read_motion(d / "motion.jsonl")).to_dict()
        if has("motion.jsonl") else None,
        "segmentation": score_segmentation(d / "segmentation.npz", records) if has("segmentation.npz") else None,
        "mapping": mapping.evaluate_mapping(records, read_mapping(d / "mapping.jsonl")).to_dict()
        if has("mapping.jsonl") else None,
    }
