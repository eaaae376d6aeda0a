"""A corruption grid: the clean run plus one run per (corruption type, severity), then robustness.

Layout (docs/interfaces.md §4): `<out>/clean/`, `<out>/<type>-s<severity>/`, `grid.json` (the
conditions and their run directories) and `robustness.json` (RR, mRR, CE, mCE per metric and the
AUROC of 1 - R_t per corruption). A family or `all` expands to its member types (one condition each).

RoboBEV's nuScenes-C types (`Fog`, ..., `nuscenes-c` for all 8) run at levels easy / mid / hard in
their loader form (`corruptions.nuscenes_c.NuScenesCLevel`, applied by `rctad.data.stored_corrupt`),
in `<out>/<Type>-<level>/` as an `--images-from` grid names them; robustness.json then also holds
`published_baseline` (mCE / mRR against RoboBEV's published DETR3D row, `evaluation.nuscenes_c`).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

from rctad.evaluation.grid_spec import GridSpec, condition_tag
from rctad.evaluation.results import RunMetrics
from rctad.evaluation.request import EvalRequest
from rctad.evaluation.runner import evaluate_later
from rctad.utils.io import atomic_write_json
from rctad.utils.rundir import run_directory


def evaluate_grid(base: EvalRequest, spec: GridSpec, *, include_clean: bool = True, on_condition=None) -> dict:
    """Run every condition of the grid into `base.out` and write grid.json and robustness.json (rank 0
    writes them; under torchrun every rank returns the same summary)."""
    from rctad.data.nusc import shared_tables
    from rctad.runtime.encoder_cache import shared_encoder_outputs
    from rctad.runtime.distributed import session

    # clean frames recur in every condition; the nuScenes tables are read once for all of them
    with session(base.device) as info, shared_encoder_outputs(), shared_tables():
        return _evaluate_grid(base, spec, include_clean, on_condition, info.is_main)


def _evaluate_grid(base: EvalRequest, spec: GridSpec, include_clean: bool, on_condition, is_main: bool) -> dict:
    from rctad.evaluation.runner import check_request
    out = Path(base.out)
    runs: dict[str, dict] = {}
    # every schedule, the baseline and the request are checked before the first condition runs
    todo = ([("clean", None)] if include_clean else []) + [(condition_tag(n, s), spec.schedule(n, s, base.seed))
                                                           for n, s in spec.conditions()]
    if spec.baseline:
        _load_baseline(spec.baseline)
    check_request(base)
    with run_directory(out, base.overwrite, enabled=is_main) as staged:   # the grid is one unit
        for tag, schedule in todo:   # in an overlapped_scoring() block, scoring runs beside the next condition
            if on_condition is not None and is_main:
                on_condition(tag)
            req = dataclasses.replace(base, out=staged / tag, name=f"{base.name or out.name}/{tag}", corruption=schedule)
            runs[tag] = {"dir": tag, "metrics": evaluate_later(req), "corruption": None if schedule is None else schedule.record()}
        for run in runs.values():
            run["metrics"] = run["metrics"].result()
        grid = {"spec": dataclasses.asdict(spec), "conditions": {t: {"dir": r["dir"], "corruption": r["corruption"]} for t, r in runs.items()}}
        robustness = summarise(runs, spec.baseline)
        if any(isinstance(s, str) for _, s in spec.conditions()):   # nuScenes-C levels: mCE against DETR3D
            from rctad.evaluation.nuscenes_c import against_published
            robustness["published_baseline"] = against_published(runs)
        if is_main:
            atomic_write_json(staged / "grid.json", grid)
            atomic_write_json(staged / "robustness.json", robustness)
    return robustness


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
    """RR / CE per corruption and their means (metrics.md, nuScenes-C) for NDS, mAP, L2, collision, and
    pdm-open's PDMS and NC where the runs scored that protocol,
    plus the AUROC of 1 - R_t per corruption (mean over its severities)."""
    from rctad.evaluation.robustness import robustness_summary
    baseline = _load_baseline(baseline_dir) if baseline_dir else None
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


def _load_baseline(path: str) -> dict:
    import json
    from rctad.errors import UserError
    grid = Path(path) / "grid.json"
    if not grid.is_file():
        raise UserError(f"--baseline '{path}' is not a corruption-grid directory (no grid.json); run `rctad eval --corrupt ...` for the baseline first")
    conds = json.loads(grid.read_text())["conditions"]
    return {t: {"metrics": json.loads((Path(path) / c["dir"] / "metrics.json").read_text()), "corruption": c["corruption"]}
            for t, c in conds.items()}
