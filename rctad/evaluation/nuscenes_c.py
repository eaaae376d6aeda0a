"""Evaluating on nuScenes-C-layout folders (`rctad eval --images-from DIR`) and mCE / mRR against
RoboBEV's published DETR3D numbers.

`DIR` is one level folder (`<root>/<Type>/<level>`: one run, like a plain `rctad eval`) or a root
holding level folders (a grid: the clean run plus one run per level folder, written in the layout of
`rctad.evaluation.grid` so `rctad report` and `--baseline` work on it; a run's corruption record holds
`level` (the folder name) and `severity`, an integer: ours, or RoboBEV's for a nuScenes-C level). A grid's robustness.json
gains `published_baseline`: per nuScenes-C type the CE of NDS against DETR3D's published NDS
(RoboBEV `docs/results/DETR3D.md`, shipped in `rctad/corruptions/nuscenes_c_detr3d.json`), their
mean mCE and the mRR, both in percent as RoboBEV prints them (CE_c = (1 - NDS_c) / (1 - NDS_c of
DETR3D), NDS_c the mean over the levels evaluated, DETR3D's over the same levels; RR_c =
NDS_c / NDS_clean). It is only comparable
with RoboBEV's leaderboard on real nuScenes val with all 8 types at all 3 levels; otherwise
`comparable` is false and `note` says why.
"""
from __future__ import annotations

import dataclasses
import json
from importlib import resources
from pathlib import Path

from rctad.errors import UserError
from rctad.evaluation.results import RunMetrics
from rctad.evaluation.request import EvalRequest
from rctad.evaluation.runner import evaluate
from rctad.utils.io import atomic_write_json

BASELINE_FILE = "nuscenes_c_detr3d.json"


def published_baseline() -> dict:
    """RoboBEV's published DETR3D NDS per nuScenes-C type and level (labelled, with its source)."""
    return json.loads(resources.files("rctad.corruptions").joinpath(BASELINE_FILE).read_text())


def evaluate_images_from(base: EvalRequest, folder, baseline: str | None = None, on_condition=None) -> dict:
    """One run (a level folder) or a grid (a root of level folders); returns metrics or robustness."""
    from rctad.data.images_from import is_level_folder, level_folders
    folder = Path(folder)
    if not folder.is_dir():
        raise UserError(f"--images-from '{folder}' is not a directory; pass a nuScenes-C root or level folder")
    if is_level_folder(folder):
        return evaluate(dataclasses.replace(base, images_from=folder))
    levels = level_folders(folder)
    if not levels:
        raise UserError(f"--images-from '{folder}' is not nuScenes-C layout: no <Type>/<level>/CAM_* folders in it")
    return _grid(base, levels, baseline, on_condition)


def _grid(base: EvalRequest, levels, baseline, on_condition) -> dict:
    from rctad.evaluation.grid import summarise
    from rctad.evaluation.runner import corruption_record
    from rctad.utils.rundir import run_directory
    out = Path(base.out)
    todo = [("clean", None)] + [(f"{t}-{lv}", path) for t, lv, path in levels]
    runs = {}
    with run_directory(out, base.overwrite) as staged:   # the grid is one unit
        for tag, folder in todo:
            if on_condition is not None:
                on_condition(tag)
            req = dataclasses.replace(base, out=staged / tag, name=f"{base.name or out.name}/{tag}", corruption=None,
                                      images_from=folder)
            runs[tag] = {"dir": tag, "metrics": evaluate(req), "corruption": corruption_record(req)}
        atomic_write_json(staged / "grid.json", {"spec": {"images_from": str(Path(levels[0][2]).parent.parent)},
                                                 "conditions": {t: {"dir": r["dir"], "corruption": r["corruption"]}
                                                                for t, r in runs.items()}})
        robustness = summarise(runs, baseline)
        robustness["published_baseline"] = against_published(runs)
        atomic_write_json(staged / "robustness.json", robustness)
    return robustness


def against_published(runs: dict) -> dict:
    """CE / mCE and RR / mRR of NDS per nuScenes-C type against DETR3D's published numbers."""
    pub = published_baseline()
    clean = RunMetrics.from_dict(runs.get("clean", {}).get("metrics") or {}).nds
    by_type: dict[str, dict[str, float]] = {}
    for r in runs.values():
        c, nds = r.get("corruption"), RunMetrics.from_dict(r.get("metrics") or {}).nds
        if c and c["type"] in pub["per_corruption"] and nds is not None:
            by_type.setdefault(c["type"], {})[str(c.get("level", c["severity"]))] = nds
    rows = {}
    for t, vals in by_type.items():
        m = sum(vals.values()) / len(vals)
        ref = pub["per_corruption"][t]
        b = sum(ref[lv] for lv in vals) / len(vals) if all(lv in ref for lv in vals) else ref["mean"]
        rows[t] = {"NDS": m, "levels": sorted(vals), "baseline_NDS": b,
                   "CE_percent": 100.0 * (1.0 - m) / (1.0 - b),
                   "RR_percent": None if not clean else 100.0 * m / clean}
    ces = [v["CE_percent"] for v in rows.values()]
    rrs = [v["RR_percent"] for v in rows.values() if v["RR_percent"] is not None]
    return {"baseline": {k: pub[k] for k in ("label", "model", "source", "clean", "mCE_percent", "mRR_percent")},
            "per_corruption": rows, "mCE_percent": sum(ces) / len(ces) if ces else None,
            "mRR_percent": sum(rrs) / len(rrs) if rrs else None, **_comparable(runs, rows, pub)}


def _comparable(runs: dict, rows: dict, pub: dict) -> dict:
    run = RunMetrics.from_dict(runs.get("clean", {}).get("metrics") or {}).run or {}
    reasons = []
    if run.get("dataroot") and (Path(run["dataroot"]) / "rctad_synth.json").is_file():
        reasons.append("the dataroot is synthetic (rctad synth), not nuScenes")
    if (run.get("version"), run.get("split")) != ("v1.0-trainval", "val"):
        reasons.append(f"RoboBEV scores nuScenes v1.0-trainval val; this is {run.get('version')} {run.get('split')}")
    missing = [t for t in pub["per_corruption"] if t not in rows or len(rows[t]["levels"]) != 3]
    if missing:
        reasons.append(f"types without all of easy / mid / hard: {', '.join(missing)}")
    return {"comparable": not reasons,
            "note": "comparable with the RoboBEV leaderboard" if not reasons else
            "NOT comparable with RoboBEV's published DETR3D row: " + "; ".join(reasons)}


def format_published(block: dict) -> str:
    """A few lines: mCE / mRR against the published DETR3D row, per type CE, and whether comparable."""
    def pct(v):
        return "-" if v is None else f"{v:.2f}"
    b = block["baseline"]
    lines = [f"mCE {pct(block['mCE_percent'])} / mRR {pct(block['mRR_percent'])} (%, NDS) against {b['model']} "
             f"({b['label']}: mCE {b['mCE_percent']:.2f}, mRR {b['mRR_percent']:.2f}; {b['source']})",
             block["note"]]
    lines += [f"  {t:<12} NDS {v['NDS']:.4f}  CE {pct(v['CE_percent'])}  RR {pct(v['RR_percent'])}"
              for t, v in block["per_corruption"].items()]
    return "\n".join(lines)
