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

from rctad.evaluation.grid_spec import GridSpec, condition_tag
from rctad.evaluation.grid_summary import against_published, load_baseline, summarise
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
        load_baseline(spec.baseline)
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
            robustness["published_baseline"] = against_published(runs)
        if is_main:
            atomic_write_json(staged / "grid.json", grid)
            atomic_write_json(staged / "robustness.json", robustness)
    return robustness
