"""Figures of the report (matplotlib, Agg, PNG): metric against severity per corruption with and
without RCA; R_t over a scene with the corrupted frames shaded and tau drawn; the BEV view and the
six cameras (fig_bev, fig_cameras); the corruption contact sheet. Each figure that cannot be drawn
(missing file, dataroot, module) is skipped with a note; a figure never stops the report."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from rctad.reports.robustness import METRICS, condition_runs, grid_labels, metric_of, shown_metrics  # noqa: E402
from rctad.reports.figure_files import Figure, save, slug  # noqa: E402
from rctad.reports.runs import Run, RunSet, read_reliability  # noqa: E402

GRID_COLOURS = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange")
MAX_TRACES = 4


def make_figures(runset: RunSet, fig_dir: Path) -> tuple[list[Figure], list[str]]:
    """Draw every figure the inputs allow into `fig_dir`; returns the figures and notes on those skipped."""
    from rctad.reports.fig_bev import bev_figures
    from rctad.reports.fig_cameras import camera_figures, contact_sheet_figure

    figures: list[Figure] = []
    notes: list[str] = []
    for build in (severity_figures, reliability_figures, bev_figures, camera_figures, contact_sheet_figure):
        try:
            made, skipped = build(runset, fig_dir)
        except Exception as err:  # a broken input file must not stop the report: say what failed
            made, skipped = [], [f"{build.__name__} failed: {type(err).__name__}: {err}"]
        figures += made
        notes += skipped
    return figures, notes


def severity_figures(runset: RunSet, fig_dir: Path) -> tuple[list[Figure], list[str]]:
    """One PNG per grid metric (NDS, L2, collision): a panel per corruption, metric against severity,
    one line per grid (with / without RCA), the grid's clean value dashed."""
    if not runset.grids:
        return [], ["no corruption grid given: no metric-against-severity figures"]
    grids, labels = runset.grids, grid_labels(runset.grids)
    notes: list[str] = []
    by_grid = [condition_runs(g, notes) for g in grids]
    corruptions = sorted({c for d in by_grid for c, _ in d if c != "clean"})
    if not corruptions:
        return [], ["the grids hold no corrupted run: no metric-against-severity figures"]
    figures = []
    for metric, (_, _, _, name, _) in ((m, METRICS[m]) for m in shown_metrics(grids)):
        values = [metric_of(r, metric) for d in by_grid for (c, _), r in d.items() if c != "clean"]
        if all(v is None for v in values):   # e.g. PDMS scored on the clean run alone (the demo's probe run)
            notes.append(f"no corrupted grid run has {name}: its metric-against-severity figure is not drawn")
            continue
        if all(v in (None, 0.0) for v in values):
            notes.append(f"{name} is 0 in every grid run: its figure is flat at 0")
        ncols = min(4, len(corruptions))
        nrows = int(np.ceil(len(corruptions) / ncols))
        fig, axes = plt.subplots(nrows, ncols, figsize=(3.3 * ncols, 2.7 * nrows + 0.6), squeeze=False,
                                 layout="constrained")
        top = _axis_top(metric, by_grid)
        for i, (ax, corr) in enumerate(zip(axes.flat, corruptions)):
            _severity_panel(ax, corr, metric, by_grid, labels)
            # every metric here is >= 0: a zero-based scale shared by the panels keeps changes in proportion;
            # the small margin below 0 keeps lines at 0 (e.g. a collision rate of 0 %) off the axis spine
            ax.set_ylim(-0.04 * top, top)
            if i >= len(corruptions) - ncols:
                ax.set_xlabel("severity")
        for ax in list(axes.flat)[len(corruptions):]:
            ax.axis("off")
        unit = {"NDS": "NDS (%)", "L2": "L2 Avg (m)", "collision": "Collision Avg (%)", "PDMS": "PDMS (%)",
                "NC": "NC (%)"}[metric]
        fig.supylabel(unit)
        handles, leg = axes.flat[0].get_legend_handles_labels()
        fig.legend(handles, leg, loc="outside upper center", ncol=max(1, len(leg)), frameon=False)
        path = save(fig, fig_dir / f"robustness_{metric}.png")
        figures.append((f"{name} against corruption severity", path,
                        f"{unit} per corruption and severity; solid: corrupted runs, dashed: the same grid's clean "
                        f"run; one colour per grid ({', '.join(labels)}; later grids thinner with hollow markers, so "
                        "equal values stay visible). The y axis starts at 0 and is shared by "
                        "the panels; ticks mark the severities each panel holds."))
    return figures, notes


def _axis_top(metric: str, by_grid: list[dict]) -> float:
    """Upper y limit shared by a figure's panels: 10 % above the largest value (1 when all are 0);
    NDS is capped at 100 %."""
    values = [v for d in by_grid for r in d.values() if (v := metric_of(r, metric)) is not None]
    top = max(values, default=0.0) * 1.1 or 1.0
    return min(top, 100.0) if metric == "NDS" else top


def _severity_panel(ax, corr: str, metric: str, by_grid: list[dict], labels: list[str]) -> None:
    severities: set[int] = set()
    for i, (d, lab) in enumerate(zip(by_grid, labels)):
        colour = GRID_COLOURS[i % len(GRID_COLOURS)]
        pts = sorted((s, metric_of(r, metric)) for (c, s), r in d.items() if c == corr)
        pts = [(s, v) for s, v in pts if v is not None]
        if pts:
            # later grids drawn thinner and hollow so that equal values of two grids stay visible
            ax.plot(*zip(*pts), marker="o", color=colour, label=lab, linewidth=2.2 - 0.8 * min(i, 1),
                    markersize=7 - 2 * min(i, 1), markerfacecolor=colour if i == 0 else "white", zorder=3 + i)
            severities.update(s for s, _ in pts)
        clean = metric_of(d.get(("clean", 0)), metric)
        if clean is not None:
            ax.axhline(clean, color=colour, linestyle=(i * 3, (5, 3)), linewidth=1.2, label=f"{lab} clean")
    ax.set_title(corr, fontsize=10)
    held = sorted({s for d in by_grid for c, s in d if c != "clean"}) or [1, 5]   # the same x range in every panel
    ax.set_xticks(sorted(severities) or held)
    ax.set_xlim(held[0] - 0.5, held[-1] + 0.5)
    ax.grid(alpha=0.3)


def _trace_sets(runset: RunSet) -> list[tuple[str, list[tuple[str, Run]]]]:
    """Which reliability traces to draw: per corruption, its highest-severity run of every grid
    (overlaid, so RCA and no RCA share a panel); without grids, the clean runs given directly."""
    sets = []
    if runset.grids:
        notes: list[str] = []
        by_grid = [condition_runs(g, notes) for g in runset.grids]
        corruptions = sorted({c for d in by_grid for c, _ in d if c != "clean"})
        for corr in corruptions[:MAX_TRACES]:
            sevs = [{s for c, s in d if c == corr} for d in by_grid]
            common = set.intersection(*[x for x in sevs if x]) if any(sevs) else set()
            members = []
            for d, lab, have in zip(by_grid, grid_labels(runset.grids), sevs):
                if not have:                                      # this grid did not run the corruption
                    continue
                sev = max(common & have or have)                  # the same severity where possible
                members.append((f"{lab}, s{sev}", d[(corr, sev)]))
            sets.append((corr, members))
    else:
        sets = [(r.label, [(r.label, r)]) for r in runset.runs if not r.missing][:MAX_TRACES]
    return sets


def _pick_scene(df) -> str:
    """The scene with the most even mix of corrupted and clean frames (ties: first by name)."""
    counts = df.groupby("scene")["corrupted"].agg(["sum", "count"])
    mix = np.minimum(counts["sum"], counts["count"] - counts["sum"])
    return str(sorted(mix.index[mix == mix.max()])[0])


def reliability_figures(runset: RunSet, fig_dir: Path) -> tuple[list[Figure], list[str]]:
    """R_t (Eq. 2) over one scene: corrupted frames shaded, tau dashed, meta-update iterations below."""
    figures, notes = [], []
    for name, members in _trace_sets(runset):
        traces = [(lab, run, read_reliability(run, notes)) for lab, run in members]
        traces = [t for t in traces if t[2] is not None and len(t[2])]
        unscored = [lab for lab, _, df in traces if not np.isfinite(pd.to_numeric(df["R"], errors="coerce")).any()]
        if unscored:
            notes.append(f"{name}: no R_t in {', '.join(unscored)} (RCA off: reliability.csv has empty R), "
                         "left out of the R_t figure")
        traces = [t for t in traces if t[0] not in unscored]
        if traces:
            figures.append(_reliability_figure(name, traces, fig_dir))
    if not figures:
        notes.append("no run with a scored reliability.csv (RCA on): no R_t figure")
    return figures, notes


def _scene_frames(df, scene: str):
    """One scene's rows in time order (`timestamp` where the csv has it, else `frame`)."""
    rows = df[df["scene"].astype(str) == scene]
    key = "timestamp" if "timestamp" in rows and rows["timestamp"].notna().all() else "frame"
    return rows.sort_values(key)


def _duration(rows) -> str:
    """', 3.5 s' from the first to the last timestamp (microseconds), or '' without timestamps."""
    if "timestamp" not in rows or rows["timestamp"].isna().any() or len(rows) < 2:
        return ""
    ts = pd.to_numeric(rows["timestamp"], errors="coerce")
    return f", {(ts.max() - ts.min()) / 1e6:.1f} s" if ts.notna().all() else ""


def _reliability_figure(name: str, traces: list, fig_dir: Path) -> Figure:
    """R_t (Eq. 2) of each trace over the first trace's most mixed scene, with the cues and iterations."""
    scene = _pick_scene(traces[0][2])
    fig, (ax, ax_it) = plt.subplots(2, 1, figsize=(8, 4.4), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    base = _scene_frames(traces[0][2], scene)
    _shade(ax, base)
    _shade(ax_it, base)
    _cues(ax, base)
    width = 0.8 / len(traces)
    for i, (lab, run, df) in enumerate(traces):
        colour = GRID_COLOURS[i % len(GRID_COLOURS)]
        s = _scene_frames(df, scene)
        ax.plot(s["frame"], s["R"], color=colour, linewidth=2, marker=".", label=f"R_t ({lab})")
        if "iters" in s:
            fallback = (s["route"].astype(str) == "fallback").to_numpy() if "route" in s else np.zeros(len(s), bool)
            x = s["frame"].to_numpy() + (i - (len(traces) - 1) / 2) * width
            iters = pd.to_numeric(s["iters"], errors="coerce").fillna(0).to_numpy()
            ax_it.bar(x[~fallback], iters[~fallback], width=width, color=colour)
            ax_it.bar(x[fallback], iters[fallback], width=width, color="white", edgecolor=colour, hatch="///")
            if "route" in s:  # frames with no bar (0 iterations) say which route they took
                for xi, n, route in zip(x, iters, s["route"].astype(str)):
                    if n == 0 and route in ("first", "reliable"):
                        ax_it.text(xi, 0.15, route, ha="center", va="bottom", fontsize=6, color=colour, rotation=90)
    _taus(ax, traces)
    ax.set_ylim(0, 1.02)
    ax.set_ylabel("reliability")
    ax.set_title(f"{name}: scene {scene} ({len(base)} key frames{_duration(base)})", fontsize=10)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8, frameon=False)
    top = max([float(pd.to_numeric(t[2]["iters"], errors="coerce").max()) for t in traces if "iters" in t[2]] + [1.0])
    ax_it.set_ylim(0, top + 0.5)
    ax_it.set_yticks(range(0, int(top) + 1))
    ax_it.set_ylabel("meta-update\niterations", fontsize=8)
    ax_it.set_xlabel("key frame in scene (2 Hz)")
    ax_it.set_xticks(base["frame"].to_numpy())
    path = save(fig, fig_dir / f"reliability_{slug(name)}.png")
    return (f"Reliability R_t over a scene: {name}", path,
            "Grey bands: frames the corruption schedule touched. Thick lines: R_t (Eq. 2) of the incoming frame, "
            "before any repair; dashed: τ; dotted: the five cues of the first run (1 − H for entropy). Bars: "
            "Alg. 1 meta-update iterations; hatched: the frame was not restored within K_r and fell back to "
            "the warped best history; frames without a bar are labelled with their route (first / reliable).")


def _taus(ax, traces) -> None:
    """tau of each trace dashed; one line when they share it."""
    taus = {run.tau for _, run, _ in traces if run.tau is not None}
    if len(taus) == 1:
        tau = taus.pop()
        ax.axhline(tau, color="black", linestyle="--", linewidth=1, label=f"τ = {tau:.2f}")
        return
    for i, (lab, run, _) in enumerate(traces):
        if run.tau is not None:
            ax.axhline(run.tau, color=GRID_COLOURS[i % len(GRID_COLOURS)], linestyle="--", linewidth=1,
                       label=f"τ = {run.tau:.2f} ({lab})")


def _shade(ax, df) -> None:
    for frame in df.loc[df["corrupted"], "frame"]:
        ax.axvspan(frame - 0.5, frame + 0.5, color="0.85", zorder=0, linewidth=0)


def _cues(ax, df) -> None:
    cues = {"iou": ("IoU_t", "tab:green"), "conf": ("Conf_t", "tab:olive"), "entropy": ("1 − H_t", "tab:cyan"),
            "stability": ("S_t", "tab:brown"), "clarity": ("P_t", "tab:pink")}
    for col, (lab, colour) in cues.items():
        if col in df:
            y = 1.0 - df[col] if col == "entropy" else df[col]
            ax.plot(df["frame"], y, linewidth=0.9, linestyle=":", color=colour, label=lab)
