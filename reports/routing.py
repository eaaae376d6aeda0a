"""How RCA routed the frames of each grid condition (Algorithm 1): metrics.json's `reliability` block,
{"mean_R", "mean_iters", "routes": {route: frames}, "auroc"}, as rctad.evaluation.runner writes it.

Routes: "first" (a scene's first frame, empty bank), "reliable" (R_t >= tau), "repaired" (the
meta-update reached tau within K_r iterations), "fallback" (it did not: the warped best history is
used). mean_R is the mean of R_t before any repair; AUROC is that of 1 - R_t against the schedule's
corrupted frames within the run. A grid evaluated with RCA off has no score (route "off").
"""
from __future__ import annotations

import pandas as pd

from rctad.evaluation.results import dig
from rctad.reports.cells import data_lines
from rctad.reports.robustness import condition_runs, grid_labels
from rctad.reports.runs import Grid

ROUTES = ("first", "reliable", "repaired", "fallback")


def _number(value) -> float | None:
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) and value == value else None


def _row(label: str, key: tuple[str, int], run) -> dict:
    rel = (run.metrics.get("reliability") or {}) if run is not None and not run.missing else {}
    routes = rel.get("routes") if isinstance(rel.get("routes"), dict) else {}
    row = {"Grid": label, "Corruption": key[0], "Severity": key[1] if key[0] != "clean" else None,
           "mean R_t": _number(rel.get("mean_R")), "mean iterations": _number(rel.get("mean_iters"))}
    row.update({r: (int(routes[r]) if r in routes else (0 if routes else None)) for r in ROUTES})
    row["AUROC (1 − R_t)"] = _number(rel.get("auroc"))
    row["clean frames reliable"] = _number(rel.get("clean_reliable_share"))
    corrupted = rel.get("routes_corrupted") if isinstance(rel.get("routes_corrupted"), dict) else None
    row["corrupted frames: reliable / repaired / fallback"] = (
        None if corrupted is None else " / ".join(str(int(corrupted.get(r, 0))) for r in ROUTES[1:]))
    return row


def routing_table(grids: list[Grid]) -> pd.DataFrame | None:
    """One row per condition of every grid with RCA on; None when no grid has RCA on."""
    notes: list[str] = []
    rows = []
    on = [(g, lab) for g, lab in zip(grids, grid_labels(grids)) if g.rca is not False]
    for g, lab in zip(grids, grid_labels(grids)):
        if g.rca is False:
            notes.append(f"grid '{lab}' left out: RCA off, every frame routed 'off' with no R_t")
    if not on:
        return None
    for grid, lab in on:
        runs = condition_runs(grid, notes)
        for key in sorted(runs, key=lambda k: (k[0] != "clean", k[0], k[1])):
            rows.append(_row(lab, key, runs[key]))
            if dig(runs[key].metrics, "reliability") is None and not runs[key].missing:
                notes.append(f"run '{runs[key].label}' has no reliability block in metrics.json: shown as '-'")
    if any(r["Corruption"] == "clean" and r["AUROC (1 − R_t)"] is None for r in rows):
        notes.append("AUROC '-' on clean runs: no frame is corrupted, so there is nothing to detect")
    columns = ["Grid", "Corruption", "Severity", "mean R_t", "mean iterations", *ROUTES, "AUROC (1 − R_t)",
               "clean frames reliable", "corrupted frames: reliable / repaired / fallback"]
    df = pd.DataFrame(rows, columns=columns, dtype=object)
    df = df.where(pd.notna(df), None)
    all_runs = [r for g, _ in on for r in g.runs]
    df.attrs.update(title="RCA routing per condition",
                    caption="Algorithm 1's route per frame (counts): first (empty bank), reliable (R_t ≥ τ), "
                            "repaired (meta-update reached τ), fallback (not within K_r); mean R_t before repair; "
                            "AUROC of 1 − R_t for the run's corrupted frames; the share of clean frames (scene-first "
                            "frames aside) routed reliable; the routes of the corrupted frames.",
                    formats={"mean R_t": ".3f", "mean iterations": ".2f", **{r: ".0f" for r in ROUTES},
                             "AUROC (1 − R_t)": ".3f", "clean frames reliable": ".3f"},
                    notes=notes, protocols=["reliability: Eq. 2 score R_t, Algorithm 1 routing (rctad.model.rca)"],
                    data=data_lines(all_runs, with_runs=False, corruption=False))
    return df


EFFECT_METRICS = {"NDS": ("detection", "NDS"), "mIoU": ("segmentation", "mIoU"), "L2 Avg": ("planning", "L2", "avg"),
                  "Collision Avg": ("planning", "collision", "avg")}


def rca_effect_table(grids: list[Grid]) -> pd.DataFrame | None:
    """Per condition, NDS / mIoU / L2 / collision with RCA routing beside without it: the first grid with
    RCA on and tau > 0 against the first with routing off (tau 0), else the first with RCA removed; None
    unless both kinds are there."""
    on = next((g for g in grids if g.rca is True and not g.routing_off), None)
    off = next((g for g in grids if g.routing_off), None) or next((g for g in grids if g.rca is False), None)
    if on is None or off is None:
        return None
    off_what = "RCA's routing off (τ = 0: every frame accepted)" if off.routing_off else "RCA removed at inference"
    notes: list[str] = []
    runs_on, runs_off = condition_runs(on, notes), condition_runs(off, notes)
    rows = []
    for key in sorted(set(runs_on) | set(runs_off), key=lambda k: (k[0] != "clean", k[0], k[1])):
        row = {"Corruption": key[0], "Severity": key[1] if key[0] != "clean" else None}
        for name, path in EFFECT_METRICS.items():
            for side, runs in (("on", runs_on), ("off", runs_off)):
                run = runs.get(key)
                row[f"{name} RCA {side}"] = None if run is None or run.missing else _number(dig(run.metrics, *path))
        rows.append(row)
    columns = ["Corruption", "Severity"] + [f"{n} RCA {s}" for n in EFFECT_METRICS for s in ("on", "off")]
    df = pd.DataFrame(rows, columns=columns, dtype=object)
    df = df.where(pd.notna(df), None)
    df.attrs.update(title=f"RCA on vs off: grids '{on.name}' and '{off.name}'",
                    caption=f"Same checkpoint, same corruption schedule; off: {off_what}. NDS ↑, mIoU ↑ "
                            "(fractions), L2 Avg ↓ (m), collision Avg ↓ (%).",
                    formats={c: ".3f" for c in columns[2:]}, notes=notes,
                    protocols=["detection, segmentation and planning as in Tables I, III, IV"],
                    data=data_lines(on.runs + off.runs, with_runs=False, corruption=False))
    return df
