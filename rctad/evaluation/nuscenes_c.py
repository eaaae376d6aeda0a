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
`comparable` is false and `note` says why. The numbers are worked out in `grid_summary`.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

from rctad.errors import UserError
from rctad.evaluation.conditions import Condition, run_conditions
from rctad.evaluation.grid_summary import against_published, summarise
from rctad.evaluation.request import EvalRequest
from rctad.evaluation.runner import evaluate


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
    from rctad.evaluation.runner import corruption_record
    from rctad.runtime.distributed import launched_as_main
    out = Path(base.out)
    todo = [("clean", None)] + [(f"{t}-{lv}", path) for t, lv, path in levels]
    records: dict[str, dict | None] = {}

    def condition(tag: str, folder) -> Condition:
        def run(run_dir: Path) -> dict:
            req = dataclasses.replace(base, out=run_dir, name=f"{base.name or out.name}/{tag}", corruption=None,
                                      images_from=folder)
            metrics = evaluate(req)
            records[tag] = corruption_record(req)
            return metrics
        return Condition(tag, run)

    def summaries(metrics: dict) -> dict:
        runs = {t: {"dir": t, "metrics": m, "corruption": records[t]} for t, m in metrics.items()}
        robustness = summarise(runs, baseline)
        robustness["published_baseline"] = against_published(runs)
        return {"grid.json": {"spec": {"images_from": str(Path(levels[0][2]).parent.parent)},
                              "conditions": {t: {"dir": r["dir"], "corruption": r["corruption"]} for t, r in runs.items()}},
                "robustness.json": robustness}

    # the grid is one unit; under torchrun rank 0 alone writes it (each evaluate shares its metrics)
    return run_conditions(out, [condition(t, f) for t, f in todo], summaries, overwrite=base.overwrite,
                          is_main=launched_as_main(), on_condition=on_condition)["robustness.json"]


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
