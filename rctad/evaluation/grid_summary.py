"""The summary of a grid's runs, from their metrics alone (no model, no data): robustness.json.

`summarise(runs, baseline_dir)`: RR / CE per corruption and their means for NDS, mAP, L2 and collision,
and the AUROC of 1 - R_t per corruption (`rctad.evaluation.grid`); `against_published(runs)`: mCE /
mRR of NDS per nuScenes-C type against RoboBEV's published DETR3D row, its `published_baseline` block
(`rctad.evaluation.nuscenes_c`). `runs` is {tag: {"dir", "metrics", "corruption"}}.
"""
from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

from rctad.errors import UserError
from rctad.evaluation.results import RunMetrics

BASELINE_FILE = "nuscenes_c_detr3d.json"


def published_baseline() -> dict:
    """RoboBEV's published DETR3D NDS per nuScenes-C type and level (labelled, with its source)."""
    return json.loads(resources.files("rctad.corruptions").joinpath(BASELINE_FILE).read_text())


GRID_METRICS = {"NDS": ("detection", "NDS"), "mAP": ("detection", "mAP"),
                "L2": ("planning", "L2", "avg"), "collision": ("planning", "collision", "avg"),
                "PDMS": ("protocols", "planning", "pdm-open", "PDMS"), "NC": ("protocols", "planning", "pdm-open", "NC")}


def _by_corruption(runs: dict[str, dict], path: tuple[str, ...]) -> dict[str, dict[int, float | None]]:
    grid: dict[str, dict[int, float | None]] = {}
    for r in runs.values():
        c = r.get("corruption")
        if c is not None:
            grid.setdefault(c["type"], {})[c["severity"]] = RunMetrics.from_dict(r["metrics"]).value(*path)
    return grid


def summarise(runs: dict[str, dict], baseline_dir: str | None) -> dict:
    """RR / CE per corruption and their means (metrics.md, nuScenes-C) for NDS, mAP, L2, collision and
    pdm-open's PDMS and NC (where the runs scored that protocol), plus the AUROC of 1 - R_t per corruption (mean over its severities)."""
    from rctad.evaluation.robustness import robustness_summary
    baseline = load_baseline(baseline_dir) if baseline_dir else None
    clean = RunMetrics.from_dict(runs.get("clean", {}).get("metrics", {}))
    table = {}
    for name, path in GRID_METRICS.items():
        base_grid = _by_corruption(baseline, path) if baseline else None
        table[name] = (clean.value(*path), _by_corruption(runs, path), base_grid)
    aurocs = {}
    for c, by_sev in _by_corruption(runs, ("reliability", "auroc")).items():
        vals = [v for v in by_sev.values() if v is not None]
        aurocs[c] = sum(vals) / len(vals) if vals else None
    return robustness_summary(table, baseline_dir, aurocs)


def load_baseline(path: str) -> dict:
    """The runs of a `--baseline` grid directory, in the form `summarise` takes."""
    grid = Path(path) / "grid.json"
    if not grid.is_file():
        raise UserError(f"--baseline '{path}' is not a corruption-grid directory (no grid.json); run `rctad eval --corrupt ...` for the baseline first")
    conds = json.loads(grid.read_text())["conditions"]
    return {t: {"metrics": json.loads((Path(path) / c["dir"] / "metrics.json").read_text()), "corruption": c["corruption"]}
            for t, c in conds.items()}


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
