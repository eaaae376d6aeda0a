"""Beside Table I (not in the paper): planning on a frame subset, from metrics.json's `subset` block
(`rctad eval --subset hard|event:NAME`, rctad/evaluation/subsets.py) and, where the run also ran the
planning probe, `perception_dependence.subset`.

One row per run that scored a subset: the subset and its size, L2 (m) at 1 / 2 / 3 s and averaged and
the collision average of the run's own protocol, constant velocity's L2 Avg on the same frames,
pdm-open's NC and PDMS on them where scored, and the probe on them: L2 Avg with every camera black, how
far those blind plans moved, and L2 Avg without ego status. The hard subset is where an ego-status
planner cannot be right (neither constant velocity nor constant acceleration lands within 3 m at 3 s),
so this is where a planner that looks should beat the ego-status MLP.
"""
from __future__ import annotations

import pandas as pd

from rctad.evaluation.results import dig
from rctad.reports.cells import finish, head
from rctad.reports.runs import Run

L2 = ["L2 1s", "L2 2s", "L2 3s", "L2 Avg"]
COLUMNS = ["Subset"] + L2 + ["Collision Avg", "CV L2 Avg", "NC", "PDMS", "Blind L2 Avg", "Blind moved (m)",
                             "No ego status L2 Avg"]


def _percent(v) -> float | None:
    return None if v is None else 100.0 * float(v)


def _row(run: Run) -> dict:
    sub = run.metrics["subset"]
    plan, probe = sub.get("planning") or {}, dig(run.metrics, "perception_dependence", "subset") or {}
    row = {**head(run), "Subset": f"{sub.get('name')} ({sub.get('frames')} of {sub.get('of')} frames)"}
    row.update({c: dig(plan, "L2", h) for c, h in zip(L2, ("1s", "2s", "3s", "avg"))})
    row.update({"Collision Avg": dig(plan, "collision", "avg"), "CV L2 Avg": dig(plan, "baseline_cv", "L2", "avg"),
                "NC": _percent(dig(sub, "pdm-open", "NC")), "PDMS": _percent(dig(sub, "pdm-open", "PDMS")),
                "Blind L2 Avg": dig(probe, "blind_cameras", "L2_avg"),
                "Blind moved (m)": dig(probe, "blind_cameras", "displacement", "mean_m"),
                "No ego status L2 Avg": dig(probe, "no_ego_status", "L2_avg")})
    return row


def subset_planning_table(runs: list[Run]) -> pd.DataFrame | None:
    """The table of the module doc; None when no run scored a subset."""
    with_subset = [r for r in runs if not r.missing and isinstance(r.metrics.get("subset"), dict)
                   and r.metrics["subset"].get("planning")]
    if not with_subset:
        return None
    return finish([_row(r) for r in with_subset], ["Method", "Backbone"] + COLUMNS,
                  title="Table I on a frame subset (not in the paper)",
                  caption="Planning on the subset's frames only: L2 (m) ↓, collision rate (%) ↓ (the run's own "
                          "protocol), constant velocity's L2 Avg, pdm-open's NC / PDMS (%) ↑; with the planning "
                          "probe, L2 Avg with every camera black (and how far those plans moved) and without ego "
                          "status. hard: neither constant velocity nor constant acceleration within 3 m at 3 s "
                          "(docs/protocols.md).",
                  formats={c: ".2f" for c in L2 + ["Collision Avg", "CV L2 Avg", "Blind L2 Avg", "Blind moved (m)",
                                                   "No ego status L2 Avg"]} | {"NC": ".1f", "PDMS": ".1f"},
                  runs=with_subset, sections=("planning",), notes=[])
