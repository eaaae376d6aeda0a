"""A corruption grid: the clean run plus one run per (corruption type, severity), then robustness.

Layout (docs/interfaces.md §4): `<out>/clean/`, `<out>/<type>-s<severity>/`, `grid.json` (the
conditions and their run directories) and `robustness.json` (RR, mRR, CE, mCE per metric and the
AUROC of 1 - R_t per corruption). A family or `all` expands to its member types (one condition each).

RoboBEV's nuScenes-C types (`Fog`, ..., `nuscenes-c` for all 8) run at levels easy / mid / hard in
their loader form (`corruptions.nuscenes_c.NuScenesCLevel`, applied by `rctad.data.stored_corrupt`),
in `<out>/<Type>-<level>/` as an `--images-from` grid names them; robustness.json then also holds
`published_baseline` (mCE / mRR against RoboBEV's published DETR3D row). Both summaries come from `grid_summary`.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

from rctad.evaluation.conditions import Condition, run_conditions
from rctad.evaluation.grid_spec import GridSpec, condition_tag
from rctad.evaluation.grid_summary import against_published, load_baseline, summarise
from rctad.evaluation.request import EvalRequest
from rctad.evaluation.runner import evaluate_later


def evaluate_grid(base: EvalRequest, spec: GridSpec, *, include_clean: bool = True, on_condition=None,
                  clean_extras: dict | None = None) -> dict:
    """Run every condition of the grid into `base.out` and write grid.json and robustness.json (rank 0
    writes them; under torchrun every rank returns the same summary). `clean_extras`: EvalRequest fields
    that the clean condition alone takes (e.g. the demo's planning probe, extra protocols and the hard
    subset: they add blocks to its metrics.json and change none of the grid's numbers)."""
    from rctad.data.nusc import shared_tables
    from rctad.runtime.encoder_cache import shared_encoder_outputs
    from rctad.runtime.distributed import session

    # clean frames recur in every condition; the nuScenes tables are read once for all of them
    with session(base.device) as info, shared_encoder_outputs(), shared_tables():
        return _evaluate_grid(base, spec, include_clean, on_condition, info.is_main, clean_extras or {})


def _evaluate_grid(base: EvalRequest, spec: GridSpec, include_clean: bool, on_condition, is_main: bool,
                   clean_extras: dict) -> dict:
    from rctad.evaluation.runner import check_request
    out = Path(base.out)
    # every schedule, the baseline and the request are checked before the first condition runs
    todo = ([("clean", None)] if include_clean else []) + [(condition_tag(n, s), spec.schedule(n, s, base.seed))
                                                           for n, s in spec.conditions()]
    if spec.baseline:
        load_baseline(spec.baseline)
    check_request(base)
    clean_base = dataclasses.replace(base, **clean_extras)
    if clean_extras:
        check_request(clean_base)
    records = {tag: None if schedule is None else schedule.record() for tag, schedule in todo}

    def condition(tag: str, schedule) -> Condition:
        # in an overlapped_scoring() block, scoring runs beside the next condition's inference
        req = clean_base if schedule is None else base
        return Condition(tag, lambda folder: evaluate_later(dataclasses.replace(
            req, out=folder, name=f"{base.name or out.name}/{tag}", corruption=schedule)))

    def summaries(metrics: dict) -> dict:
        runs = {t: {"dir": t, "metrics": m, "corruption": records[t]} for t, m in metrics.items()}
        grid = {"spec": dataclasses.asdict(spec), "conditions": {t: {"dir": r["dir"], "corruption": r["corruption"]} for t, r in runs.items()}}
        robustness = summarise(runs, spec.baseline)
        if any(isinstance(s, str) for _, s in spec.conditions()):   # nuScenes-C levels: mCE against DETR3D
            robustness["published_baseline"] = against_published(runs)
        return {"grid.json": grid, "robustness.json": robustness}

    return run_conditions(out, [condition(t, s) for t, s in todo], summaries, overwrite=base.overwrite,
                          is_main=is_main, on_condition=on_condition)["robustness.json"]   # the grid is one unit
