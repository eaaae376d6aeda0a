"""Robustness tables from corruption grids: corruption x severity values with and without RCA, and
per grid the resilience rate, corruption error and how well R_t flags corrupted frames.

The numbers come from each grid's robustness.json as `rctad.evaluation.grid` writes it:
{"protocol", "baseline", "metrics": {metric: {"per_corruption": {c: {"value", "RR", "CE"}}, "mRR", "mCE"}},
"auroc": {c: v}}. The protocol (shared/notes/metrics.md, after RoboBEV / nuScenes-C and ImageNet-C) is
that of `rctad.evaluation.robustness`: severities pooled by their mean; RR = m / m_clean for NDS, PDMS
and NC (pdm-open, where the runs scored it) and m_clean / m for L2 and collision (so 1 = unaffected, < 1 = degraded for all three); CE against the
named baseline grid. Where robustness.json is absent or lacks a value, RR is computed here from the
grid's runs with those same functions and AUROC from their reliability.csv (noted); CE stays "-".
"""
from __future__ import annotations


import numpy as np
import pandas as pd

from rctad.evaluation.results import dig
from rctad.evaluation.robustness import HIGHER_IS_BETTER, PROTOCOL, pool_severities, reliability_auroc, resilience_rate
from rctad.reports.cells import data_lines, protocols
from rctad.reports.runs import Grid, Run, read_reliability

# metric name in robustness.json -> (section, key path, scale to the shown unit, column label, format)
METRICS = {
    "NDS": ("detection", ("NDS",), 100.0, "NDS", ".1f"),
    "L2": ("planning", ("L2", "avg"), 1.0, "L2 Avg", ".2f"),
    "collision": ("planning", ("collision", "avg"), 1.0, "Collision Avg", ".2f"),
    "PDMS": ("protocols", ("planning", "pdm-open", "PDMS"), 100.0, "PDMS", ".1f"),   # `--protocol pdm-open` runs
    "NC": ("protocols", ("planning", "pdm-open", "NC"), 100.0, "NC", ".1f"),
}


OPTIONAL = ("PDMS", "NC")   # shown only where some run of the grids scored pdm-open


def shown_metrics(grids: list[Grid]) -> list[str]:
    """METRICS' names to show: the core ones always, PDMS / NC where a run of the grids has them."""
    runs = [r for g in grids for r in g.runs]
    return [m for m in METRICS if m not in OPTIONAL or any(metric_of(r, m) is not None for r in runs)]


def metric_of(run: Run | None, metric: str) -> float | None:
    """A grid metric of one run in its shown unit (NDS %, L2 m, collision %), or None."""
    if run is None or run.missing:
        return None
    section, keys, scale, _, _ = METRICS[metric]
    v = dig(run.metrics, section, *keys)
    return float(v) * scale if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def grid_labels(grids: list[Grid]) -> list[str]:
    """'RCA' / 'no RCA' per grid, made unique with the grid name where two share a label."""
    labels = [g.label for g in grids]
    return [f"{lab} ({g.name})" if labels.count(lab) > 1 else lab for lab, g in zip(labels, grids)]


def condition_runs(grid: Grid, notes: list[str]) -> dict[tuple[str, int], Run]:
    """(corruption type, severity) -> run; ('clean', 0) for the clean condition."""
    out: dict[tuple[str, int], Run] = {}
    for run in grid.runs:
        c = run.corruption
        key = (str(c.get("type")), int(c.get("severity") or 0)) if c else ("clean", 0)
        if key in out:
            notes.append(f"grid '{grid.name}' holds two runs for {key[0]} s{key[1]}: using '{out[key].name}'")
            continue
        out[key] = run
    return out


def severity_table(grids: list[Grid]) -> pd.DataFrame:
    """Corruption x severity -> NDS (%), L2 Avg (m), collision Avg (%), one column per grid (with / without RCA)."""
    notes: list[str] = []
    labels = grid_labels(grids)
    by_grid = [condition_runs(g, notes) for g in grids]
    keys = sorted({k for d in by_grid for k in d}, key=lambda k: (k[0] != "clean", k[0], k[1]))
    columns, formats = ["Corruption", "Severity"], {}
    shown = shown_metrics(grids)
    for metric, (_, _, _, name, fmt) in ((m, METRICS[m]) for m in shown):
        for lab in labels:
            columns.append(f"{name} ({lab})")
            formats[columns[-1]] = fmt
    rows = []
    for key in keys:
        row = {"Corruption": key[0], "Severity": key[1] if key[0] != "clean" else None}
        for metric, (_, _, _, name, _) in ((m, METRICS[m]) for m in shown):
            for lab, d in zip(labels, by_grid):
                row[f"{name} ({lab})"] = metric_of(d.get(key), metric)
        rows.append(row)
    for lab, d in zip(labels, by_grid):
        lacking = [f"{k[0]} s{k[1]}" for k in keys if k not in d]
        if lacking:
            notes.append(f"grid '{lab}' has no run for {', '.join(lacking)}: shown as '-'")
    if len(grids) == 1:
        other = "false" if grids[0].rca is not False else "true"
        notes.append(f"only one grid given: evaluate the same checkpoint again with `--set rca.enabled={other}` and "
                     "the same --corrupt / --severity / --frames into another grid, and pass both, to compare")
    notes += schedule_notes(grids, labels)
    runs = [r for g in grids for r in g.runs]
    df = pd.DataFrame(rows, columns=columns, dtype=object)
    df = df.where(pd.notna(df), None)
    df.attrs.update(title="Robustness: corruption x severity",
                    caption="NDS ↑ in %, L2 Avg ↓ in m, collision Avg ↓ in %; columns per grid, with and without RCA.",
                    formats=formats, notes=notes,
                    protocols=protocols(runs, "detection", "planning", with_runs=False),
                    data=data_lines(runs, with_runs=False, corruption=False))
    return df


def schedule_notes(grids: list[Grid], labels: list[str]) -> list[str]:
    """The corruption schedule of each grid (grid.json `spec`): which frames and cameras were corrupted."""
    seen: dict[str, list[str]] = {}
    for grid, lab in zip(grids, labels):
        spec = grid.spec.get("spec") if isinstance(grid.spec.get("spec"), dict) else {}
        if not spec:
            continue
        text = (f"corruption schedule: frames {spec.get('frames', '?')}, cameras {spec.get('cameras', '?')}"
                + (f", CE baseline {spec['baseline']}" if spec.get("baseline") else ""))
        seen.setdefault(text, []).append(lab)
    return [f"{t} (grids: {', '.join(n)})" for t, n in seen.items()]


def _from_json(robustness: dict | None, metric: str, key: str, corruption: str | None = None) -> float | None:
    """metrics[metric].per_corruption[corruption][key] (RR, CE) or metrics[metric][key] (mRR, mCE)."""
    block = dig(robustness or {}, "metrics", metric)
    value = dig(block, "per_corruption", corruption, key) if corruption is not None else dig(block, key)
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None


def _raw(run: Run | None, metric: str) -> float | None:
    """The metric in metrics.json's own unit (NDS as a fraction), as robustness.json pools it."""
    value = metric_of(run, metric)
    return None if value is None else value / METRICS[metric][2]


def _computed_rr(runs: dict[tuple[str, int], Run], corruption: str, metric: str) -> float | None:
    """RR from the grid's own runs, by rctad.evaluation.robustness (severities pooled by the mean)."""
    clean = _raw(runs.get(("clean", 0)), metric)
    pooled = pool_severities({s: _raw(r, metric) for (c, s), r in runs.items() if c == corruption})
    if clean is None or pooled is None:
        return None
    return resilience_rate(pooled, clean, HIGHER_IS_BETTER[metric])


def _computed_auroc(runs: dict[tuple[str, int], Run], corruption: str, notes: list[str]) -> float | None:
    """AUROC of 1 - R_t against the schedule's corrupted flag, pooled over the corruption's severities;
    frames without a score (RCA off writes an empty R) are left out, None when no frame has one."""
    frames = [read_reliability(r, notes) for (c, _), r in runs.items() if c == corruption]
    frames = [f for f in frames if f is not None]
    if not frames:
        return None
    df = pd.concat(frames)
    r = pd.to_numeric(df["R"], errors="coerce").to_numpy(dtype=float)
    scored = np.isfinite(r)
    if not scored.any():
        return None
    return reliability_auroc(r[scored], df["corrupted"].to_numpy(dtype=bool)[scored])


def _undefined_notes(rows: list[dict], runs: dict[tuple[str, int], Run]) -> list[str]:
    """Why an RR is '-' although the grid has the metric: a ratio that would divide by zero."""
    notes = []
    for m in (m for m in METRICS if rows and f"RR {m}" in rows[0]):
        clean = _raw(runs.get(("clean", 0)), m)
        gaps = [r["Corruption"] for r in rows[:-1] if r[f"RR {m}"] is None]
        if not gaps or (clean is None and all(_raw(x, m) is None for x in runs.values())):
            continue
        if HIGHER_IS_BETTER[m] and clean == 0:
            why = f"the clean {m} is 0 and RR divides by it"
        elif not HIGHER_IS_BETTER[m]:
            why = f"RR = clean / corrupted {m} and the corrupted value is 0 (or missing)"
        else:
            why = f"the clean or corrupted {m} is missing"
        notes.append(f"RR {m} '-' for {', '.join(gaps)}: {why}")
    return notes


def resilience_table(grid: Grid) -> pd.DataFrame:
    """Per corruption: RR and CE of NDS, L2, collision, and AUROC of 1 - R_t; last row the means (mRR, mCE)."""
    notes: list[str] = []
    runs = condition_runs(grid, notes)
    rob = grid.robustness
    corruptions = sorted({c for c, _ in runs if c != "clean"})
    shown = shown_metrics([grid])
    columns = ["Corruption"] + [f"RR {m}" for m in shown] + [f"CE {m}" for m in shown] + ["AUROC (1 − R_t)"]
    rows, computed = [], set()
    for corr in corruptions:
        row = {"Corruption": corr}
        for m in shown:
            rr = _from_json(rob, m, "RR", corr)
            if rr is None:
                rr = _computed_rr(runs, corr, m)
                computed.update(["RR"] if rr is not None else [])
            row[f"RR {m}"] = rr
            row[f"CE {m}"] = _from_json(rob, m, "CE", corr)
        auc = dig(rob or {}, "auroc", corr)
        if auc is None:
            auc = _computed_auroc(runs, corr, notes)
            computed.update(["AUROC"] if auc is not None else [])
        row["AUROC (1 − R_t)"] = auc
        rows.append(row)
    rows.append(_mean_row(rows, rob, shown))
    if computed:
        notes.append(f"{' and '.join(sorted(computed))} computed by the report from the grid's runs "
                     "(robustness.json lacks them)")
    notes += _undefined_notes(rows, runs)
    if grid.rca is False:
        notes.append("AUROC '-': RCA is off in this grid, so no R_t is scored (reliability.csv has empty R)")
    pub = (rob or {}).get("published_baseline")
    if pub:  # an `rctad eval --images-from` grid (rctad.evaluation.nuscenes_c)
        notes.append(f"nuScenes-C: mCE {_pct(pub.get('mCE_percent'))} / mRR {_pct(pub.get('mRR_percent'))} (%, NDS) "
                     f"against {pub['baseline']['model']} ({pub['baseline']['label']}; {pub['baseline']['source']}); "
                     f"{pub['note']}")
    if rob and rob.get("baseline"):
        notes.append(f"CE baseline: {rob['baseline']}")
    elif all(r[f"CE {m}"] is None for r in rows for m in shown):
        notes.append("no CE baseline named in robustness.json: CE and mCE show '-'")
    df = pd.DataFrame(rows, columns=columns, dtype=object)
    df = df.where(pd.notna(df), None)
    df.attrs.update(title=f"Robustness summary: grid '{grid.name}' ({grid.label})",
                    caption="RR: 1 = unaffected, < 1 = degraded (NDS: corrupted / clean; L2 and collision: "
                            "clean / corrupted; severities pooled by the mean). CE: against the baseline grid, < 1 = "
                            "fewer errors. AUROC of 1 − R_t for detecting the corrupted frames (0.5 = chance). "
                            "Last row: mRR, mCE, mean AUROC.",
                    formats={c: ".3f" for c in columns[1:]}, notes=notes,
                    protocols=[f"robustness: {(rob or {}).get('protocol') or PROTOCOL}"]
                    + protocols(grid.runs, "detection", "planning", with_runs=False),
                    data=data_lines(grid.runs, with_runs=False, corruption=False))
    return df


def _pct(v) -> str:
    return "-" if v is None else f"{v:.2f}"


def _mean_row(rows: list[dict], rob: dict | None, shown: list[str]) -> dict:
    out = {"Corruption": "mean (mRR / mCE)"}
    for kind, mean_key in (("RR", "mRR"), ("CE", "mCE")):
        for m in shown:
            given = _from_json(rob, m, mean_key)
            vals = [r[f"{kind} {m}"] for r in rows if r[f"{kind} {m}"] is not None]
            out[f"{kind} {m}"] = given if given is not None else (float(np.mean(vals)) if vals else None)
    vals = [r["AUROC (1 − R_t)"] for r in rows if r["AUROC (1 − R_t)"] is not None]
    out["AUROC (1 − R_t)"] = float(np.mean(vals)) if vals else None
    return out


def robustness_tables(grids: list[Grid]) -> list[pd.DataFrame]:
    """The corruption x severity table over all grids, then one summary table per grid."""
    if not grids:
        return []
    return [severity_table(grids)] + [resilience_table(g) for g in grids]
