"""Prediction files of a run (docs/interfaces.md §3): their format, atomic writers and readers. The
files are scored by `scoring.score_predictions`; other systems' outputs in the same format are read
the same way.

Files under `predictions/`:
- `detection.json`, `tracking.json`: devkit submissions in the global frame (`detection.py`,
  `tracking.py`), with every sample token of the records present.
- `planning.jsonl`: `{sample_token, command, plan: [6][2], plans_per_command: [3][6][2]}`, ego frame.
- `motion.jsonl`: `{sample_token, agents: [{center: [x, y], score, label, trajectories: [K][12][2],
  mode_scores: [K]}]}`, absolute ego-frame positions. The writer keeps the agents that the motion
  protocol evaluates (score >= 0.2) and rounds positions to 1 mm; `label` is a DETECTION_CLASSES name
  (an integer index is read too).
- `segmentation.npz`: `tokens` (S,), `pred` (S, C, H, W) uint8 (already thresholded), `grid`
  [range_m, H, W] (range NaN when the writer was not told it).
- `mapping.jsonl`: `{sample_token, polylines: [{label, score, points: [P][2]}]}` for every map query
  (AP needs the whole ranking); `label` is a MAP_CLASSES name (an index is read too).
A missing file means the task is not scored (its metrics are null). Which task reads which file, and
with which reader here: the task table, rctad/evaluation/tasks.py.
"""
from __future__ import annotations

import io
import json
import math
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from rctad.config import DETECTION_CLASSES, MAP_CLASSES
from rctad.data.records import SampleRecord
from rctad.errors import UserError
from rctad.evaluation import detection, mapping, motion, tracking
from rctad.geometry import BevGrid
from rctad.schemas import jsonl_rows, loads, read_text
from rctad.schemas.segmentation import read_archive
from rctad.utils.io import atomic_write_bytes, atomic_write_json, atomic_write_text


def _r(a, digits: int = 3):
    return np.round(np.asarray(a, dtype=np.float64), digits).tolist()


def write_jsonl(path: Path, rows: Iterable[dict]) -> None:
    atomic_write_text(path, "".join(json.dumps(r, separators=(",", ":")) + "\n" for r in rows))


def read_jsonl(path: Path) -> list[dict]:
    """Every row of a JSON-lines file (one line for a file that is not UTF-8 JSON)."""
    return [row for _, row in jsonl_rows(Path(path), "rewrite the predictions")]


def read_json(path: Path) -> dict:
    """A devkit submission's JSON (checked against its schema by `inputs.check_predictions`)."""
    data = loads(read_text(Path(path), "rewrite the predictions"), Path(path), None, "rewrite the predictions")
    if not isinstance(data, dict) or not isinstance(data.get("results"), dict):
        raise UserError(f"{path} is not a devkit submission (needs a 'results' mapping of sample tokens)")
    return data


# ---- writers ---------------------------------------------------------------------------------------

def _agents(p) -> list[dict]:
    if p.motion is None:
        return []
    keep = np.flatnonzero(np.asarray(p.scores) >= motion.SCORE_THRESHOLD)
    k = p.motion.shape[1]
    mode_scores = p.motion_scores if p.motion_scores is not None else np.full((len(p.scores), k), 1.0 / k)
    return [{"center": _r(p.boxes[i, :2]), "score": float(p.scores[i]), "label": DETECTION_CLASSES[int(p.labels[i])],
             "trajectories": _r(p.motion[i]), "mode_scores": _r(mode_scores[i], 5)} for i in keep]


def _polylines(p) -> list[dict]:
    if p.map_points is None:
        return []
    return [{"label": MAP_CLASSES[int(l)], "score": float(s), "points": _r(pts)}
            for l, s, pts in zip(p.map_labels, p.map_scores, p.map_points)]


def write_predictions(pred_dir: str | Path, predictions: Sequence, records: Sequence[SampleRecord],
                      grid: BevGrid | None = None) -> Path:
    """Write the files above from per-sample predictions (`outputs.SamplePrediction`), each atomically."""
    out = Path(pred_dir)
    out.mkdir(parents=True, exist_ok=True)
    by_token = {r.token: r for r in records}
    det = {r.token: [] for r in records}
    trk = {r.token: [] for r in records}
    plans, motions, maps, seg_tokens, seg_preds = [], [], [], [], []
    for p in predictions:
        rec = by_token.get(p.sample_token)
        if rec is None:
            raise ValueError(f"prediction for sample {p.sample_token} has no record in this split")
        det[p.sample_token] = detection.detection_entries(rec, p.boxes, p.scores, p.labels)
        trk[p.sample_token] = tracking.tracking_entries(rec, p.boxes, p.scores, p.labels, p.track_ids)
        if p.plan is not None:
            plans.append({"sample_token": p.sample_token, "command": int(p.command), "plan": _r(p.plan, 4),
                          "plans_per_command": None if p.plans_per_command is None else _r(p.plans_per_command, 4)})
        motions.append({"sample_token": p.sample_token, "agents": _agents(p)})
        maps.append({"sample_token": p.sample_token, "polylines": _polylines(p)})
        if p.seg is not None:
            seg_tokens.append(p.sample_token)
            seg_preds.append(np.asarray(p.seg, dtype=np.uint8))
    atomic_write_json(out / "detection.json", detection.make_submission(det))
    atomic_write_json(out / "tracking.json", tracking.make_submission(trk))
    if plans:   # a model without plans leaves planning unscored (an empty file is refused as input)
        write_jsonl(out / "planning.jsonl", plans)
    write_jsonl(out / "motion.jsonl", motions)
    write_jsonl(out / "mapping.jsonl", maps)
    if seg_preds:
        write_segmentation(out / "segmentation.npz", seg_tokens, np.stack(seg_preds), grid)
    return out


def write_segmentation(path: Path, tokens: Sequence[str], pred: np.ndarray, grid: BevGrid | None) -> None:
    h, w = pred.shape[-2:]
    g = np.array([grid.range if grid is not None else math.nan, h, w], dtype=np.float64)
    buf = io.BytesIO()
    np.savez_compressed(buf, tokens=np.array(list(tokens), dtype=str), pred=pred.astype(np.uint8), grid=g)
    atomic_write_bytes(path, buf.getvalue())


# ---- readers ---------------------------------------------------------------------------------------

def read_plans(path: Path) -> dict[str, np.ndarray]:
    out = {}
    for row in read_jsonl(path):
        plan = np.asarray(row.get("plan"), dtype=np.float64)
        if plan.ndim != 2 or plan.shape[1] != 2:
            raise UserError(f"{path}: plan of sample {row.get('sample_token')} must be [T][2], got shape {plan.shape}")
        out[row["sample_token"]] = plan
    return out


def read_ego_plans(path: Path) -> dict[str, np.ndarray] | None:
    """`read_plans` of a file whose rows are all in the ego frame; None where a row is in the lidar frame
    (such a file is scored by the lidar-frame protocols only, not in the ego-frame "planning" block)."""
    if not all(r.get("frame", "ego") == "ego" for r in read_jsonl(path)):
        return None
    return read_plans(path)


def read_motion(path: Path) -> dict[str, list[motion.AgentPrediction]]:
    return {row["sample_token"]: motion.agents_from_json(row.get("agents", [])) for row in read_jsonl(path)}


def read_mapping(path: Path) -> dict[str, list[mapping.MapPrediction]]:
    return {row["sample_token"]: mapping.polylines_from_json(row.get("polylines", [])) for row in read_jsonl(path)}


def read_segmentation(path: Path) -> tuple[list[str], np.ndarray, np.ndarray]:
    """tokens (S,), pred (S, C, H, W) of 0 / 1, grid [range_m, H, W]; anything else is refused."""
    return read_archive(Path(path))

