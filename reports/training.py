"""Training runs in the report: what `rctad train` wrote (summary.json, metrics.jsonl), as a table and
a loss curve. A training run directory is recognised by its summary.json beside metrics.jsonl."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

SMOOTH = 20   # steps in the running mean of the plotted loss


@dataclass
class TrainingRun:
    path: Path
    label: str
    summary: dict
    steps: list[dict] = field(default_factory=list)   # metrics.jsonl rows: stage, step, total, lr, ...


def is_training_run(path: Path) -> bool:
    return (path / "summary.json").is_file() and (path / "metrics.jsonl").is_file()


def read_training_run(path: Path, label: str | None = None) -> TrainingRun:
    summary = json.loads((path / "summary.json").read_text())
    rows = []
    for line in (path / "metrics.jsonl").read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except ValueError:
            continue      # a line cut by a kill: the rest of the log is still read
    return TrainingRun(path, label or path.name, summary, rows)


def training_table(runs: list[TrainingRun]) -> str:
    lines = ["| training run | stage | steps done / planned | stopped by | last total loss | wall |", "|---|---|---|---|---|---|"]
    for run in runs:
        wall = run.summary.get("wall_s")
        for st in run.summary.get("stages", []):
            last = [r for r in run.steps if r.get("stage") == st.get("stage") and "total" in r]
            loss = f"{last[-1]['total']:.3f}" if last else "-"
            lines.append(f"| {run.label} | {st.get('stage')} | {st.get('step')} / {st.get('total')} | "
                         f"{st.get('stopped_by') or 'all steps'} | {loss} | "
                         f"{'-' if wall is None else f'{wall / 60:.1f} min (whole run)'} |")
    return "\n".join(lines)


def loss_curve(run: TrainingRun, path: Path) -> Path | None:
    """Total loss against the global step (running mean over SMOOTH steps), one colour per stage."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rctad.reports.figure_files import save
    rows = [r for r in run.steps if "total" in r and "step" in r]
    if not rows:
        return None
    fig, ax = plt.subplots(figsize=(7, 3.2))
    offset = 0
    for stage in sorted({r["stage"] for r in rows}):
        part = [r for r in rows if r["stage"] == stage]
        x = [offset + r["step"] for r in part]
        y = [r["total"] for r in part]
        smooth = [sum(y[max(0, i - SMOOTH + 1): i + 1]) / len(y[max(0, i - SMOOTH + 1): i + 1]) for i in range(len(y))]
        ax.plot(x, y, color=f"C{stage - 1}", alpha=0.25, linewidth=0.8)
        ax.plot(x, smooth, color=f"C{stage - 1}", label=f"stage {stage} (mean of {SMOOTH} steps)")
        offset = x[-1]
    ax.set_xlabel("optimiser step (stages in turn)")
    ax.set_ylabel("total loss (Eq. 15)")
    ax.set_title(f"Training loss: {run.label}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save(fig, path)
