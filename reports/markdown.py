"""`write_report`: run directories -> one markdown report with the paper's Tables I-X, the robustness
tables and figures (PNG files in `<out stem>_figures/`, linked relatively). Written atomically."""
from __future__ import annotations

import datetime as dt
import os
from pathlib import Path
from typing import Callable

import pandas as pd

from rctad.errors import UserError
from rctad.reports.cells import corruption_text
from rctad.reports.paper import paper_label, paper_table
from rctad.reports.render import markdown_table
from rctad.reports.robustness import robustness_tables
from rctad.reports.runs import Run, RunSet, load_runs
from rctad.reports.tables import EXTRA_TABLES, PAPER_TABLES, VARIANT_TABLES, task_table, task_tables
from rctad.utils.io import atomic_write_text
from rctad.utils.rundir import run_directory


def write_report(run_dirs: list[Path], out: Path, include_paper: bool = True) -> Path:
    """Write the markdown report for `run_dirs` to `out` (figures beside it) and return its path."""
    out = Path(out)
    if out.suffix.lower() != ".md":
        raise UserError(f"report path '{out}' must end in .md (e.g. --out report.md)")
    if not run_dirs:
        raise UserError("no run directories given: pass one or more runs/<name> paths")
    out.parent.mkdir(parents=True, exist_ok=True)
    from rctad.reports.closed_loop import closed_loop_section, split_closed_loop
    drives, others = split_closed_loop([Path(p) for p in run_dirs])
    runset = load_runs(others) if others or not drives else RunSet()
    fig_dir = out.parent / f"{out.stem}_figures"
    from rctad.reports.figures import make_figures  # matplotlib only when a report is written

    # the figures are drawn into a staging folder that replaces fig_dir as a whole (rctad.utils.rundir);
    # the markdown links to their final place and is written last
    with run_directory(fig_dir, overwrite=True, what="report figures") as staging:
        def link(png: Path) -> str:
            png = Path(png)
            final = fig_dir / png.relative_to(staging) if png.is_relative_to(staging) else png
            return os.path.relpath(final, out.parent).replace(os.sep, "/")
        figures, fig_notes = make_figures(runset, staging)
        parts = [_summary(runset, run_dirs)]
        parts.append(_tables_section(runset, include_paper))
        parts.append(_robustness_section(runset))
        parts.append(_training_section(runset, staging, link))
        parts.append(_figures_section(figures, fig_notes, link))
        parts.append(closed_loop_section(drives, staging, link))
    atomic_write_text(out, "\n\n".join(p for p in parts if p) + "\n")
    return out


def _when(run: Run) -> str:
    try:
        stamp = (run.path / "metrics.json").stat().st_mtime
    except OSError:
        return "-"
    return dt.datetime.fromtimestamp(stamp, dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")


def _run_rows(runs: list[Run], kind: str) -> list[dict]:
    rows = []
    for r in runs:
        info = r.info
        corr = r.corruption
        rows.append({
            "Run": r.label, "Kind": f"{kind} (missing)" if r.missing else ("bench" if r.is_bench else kind),
            "Path": str(r.path),
            "Preset": info.get("preset"), "Checkpoint": info.get("checkpoint"),
            "Data": f"{r.version or '-'} / {r.split or '-'}" if info.get("version") or r.split else None,
            "Dataroot": r.dataroot or ("embedded synthetic set" if info.get("version") else None),
            "Device": info.get("device"), "Seed": info.get("seed"),
            "Corruption": None if r.missing or r.is_bench else corruption_text(corr),
            "Written": _when(r) if not r.missing else None})
    return rows


def _summary(runset: RunSet, run_dirs: list[Path]) -> str:
    now = dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    rows = _run_rows(runset.runs, "run") + _run_rows(runset.ablation_runs, "ablation variant")
    lines = ["# RCT-AD report", "",
             f"Generated {now} by `rctad report` from {len(run_dirs)} path(s): "
             + ", ".join(f"`{p}`" for p in run_dirs) + ".", "", "## Summary", ""]
    if rows:
        lines.append(markdown_table(pd.DataFrame(rows, dtype=object), {}))
    for g in runset.grids:
        conds = [r.corruption for r in g.runs if r.corruption]
        types = sorted({str(c.get("type")) for c in conds})
        sevs = sorted({int(c.get("severity") or 0) for c in conds})
        first = next((r for r in g.runs if not r.missing), None)
        data = (f"; data {first.info.get('version')} / {first.info.get('split')} at {first.dataroot or '-'}, "
                f"device {first.info.get('device') or '-'}, written {_when(first)}") if first else ""
        lines += ["", f"- Corruption grid `{g.path}` ({g.label}): {len(g.runs)} run(s); "
                      f"{', '.join(types) or 'no corruption'} at severities {', '.join(map(str, sevs)) or '-'}"
                      + ("; clean run present" if g.clean else "; no clean run") + data]
    devices = sorted({str(r.info.get("device")) for r in runset.all_runs if r.info.get("device")})
    lines += ["", f"- Devices: {', '.join(devices) or '-'}"]
    if runset.notes:
        lines += ["", "Notes on the inputs:", ""] + [f"- {n}" for n in runset.notes]
    return "\n".join(lines)


def _table_block(df: pd.DataFrame) -> list[str]:
    lines = [f"### {df.attrs['title']}", "", df.attrs["caption"], "", markdown_table(df), ""]
    lines += [f"Protocol: {p}" for p in df.attrs.get("protocols") or ["- (no protocol recorded)"]]
    lines += [f"Planner inputs: {p}" for p in df.attrs.get("inputs") or []]
    lines += [""] + [f"Data: {d}" for d in df.attrs.get("data") or ["- (no run)"]]
    notes = df.attrs.get("notes") or []
    if notes:
        lines += ["", "Notes:", ""] + [f"- {n}" for n in notes]
    # a trailing double space keeps each Protocol/Planner inputs/Data line on its own line in rendered markdown
    return [f"{line}  " if line.startswith(("Protocol:", "Planner inputs:", "Data:")) else line for line in lines]


def _paper_block(table_id: str, measured: pd.DataFrame) -> list[str]:
    df = paper_table(table_id)
    if df is None:
        return []
    return ["", f"**{paper_label().capitalize()}** (Table {table_id}; not measured here, for comparison only). "
            + df.attrs["caption"], "", markdown_table(df, measured.attrs.get("formats", {}))]


def _tables_section(runset: RunSet, include_paper: bool) -> str:
    lines = ["## Tables I-X", "", "Tables I-V and X list the runs given directly and the clean run of each corruption grid."]
    if runset.ablation_runs:
        lines += ["Tables VI-IX list the variants of the ablation directories.", ""]
    else:
        lines += ["No ablation directory given: Tables VI-IX list the clean runs given directly.", ""]
    for table_id, build in PAPER_TABLES.items():
        runs = runset.variant_runs if table_id in VARIANT_TABLES else runset.table_runs
        df = build(runs)
        lines += _table_block(df)
        if include_paper:
            lines += _paper_block(table_id, df)
        extra = EXTRA_TABLES[table_id](runs) if table_id in EXTRA_TABLES else None
        if extra is not None:
            lines += [""] + _table_block(extra)
        lines.append("")
    for task in task_tables():   # a task of rctad/evaluation/tasks.py without a paper table of its own
        lines += _table_block(task_table(task, runset.table_runs)) + [""]
    return "\n".join(lines)


def _robustness_section(runset: RunSet) -> str:
    tables = robustness_tables(runset.grids)
    if not tables:
        return "## Robustness\n\nNo corruption grid given (a directory with grid.json): no robustness tables."
    from rctad.reports.routing import rca_effect_table, routing_table

    extra = [t for t in (routing_table(runset.grids), rca_effect_table(runset.grids)) if t is not None]
    lines = ["## Robustness", ""]
    for df in tables + extra:
        lines += _table_block(df) + [""]
    return "\n".join(lines)


def _training_section(runset: RunSet, fig_dir: Path, link: Callable[[Path], str]) -> str:
    """Training runs given to the report: steps per stage, how each stage ended, and the loss curve."""
    if not runset.trainings:
        return ""
    from rctad.reports.figure_files import slug
    from rctad.reports.training import loss_curve, training_table
    lines = ["## Training runs", "", training_table(runset.trainings), ""]
    for run in runset.trainings:
        png = loss_curve(run, fig_dir / f"loss_{slug(run.label)}.png")
        if png is not None:
            lines += [f"![Training loss of {run.label}]({link(png)})", ""]
    return "\n".join(lines)


def _figures_section(figures: list[tuple[str, Path, str]], notes: list[str], link: Callable[[Path], str]) -> str:
    lines = ["## Figures", ""]
    for title, path, caption in figures:
        lines += [f"### {title}", "", f"![{title}]({link(path)})", "", caption, ""]
    if notes:
        lines += ["Figures not drawn or drawn in part:", ""] + [f"- {n}" for n in notes]
    return "\n".join(lines)
