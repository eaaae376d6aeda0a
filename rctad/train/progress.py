"""What the user sees while training, and the JSONL metrics log in the run directory (one line per step).

The progress line keeps to what must always be visible, in this order, within ~70 columns:
`stage 1  12/480  loss 8.733  0:01:40  ETA 1:05:00  0.12 it/s  ━━━━━━`. The per-term breakdown (det,
heatmap, seg, map, motion, plan, mem, lr) goes to a second line that a narrow terminal may cut, and in
full to metrics.jsonl.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

from rich.console import Console, Group
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.text import Text

SHOWN_TERMS = ("det", "heatmap", "seg", "map", "motion", "plan", "mem")   # the second line


class _TwoLineProgress(Progress):
    """A rich Progress whose first line is the essentials and whose second line (cut, never wrapped)
    is the loss breakdown."""

    detail: str = ""

    def get_renderables(self):
        table = self.make_tasks_table(self.tasks)
        if not self.detail:
            yield table
            return
        yield Group(table, Text(self.detail, no_wrap=True, overflow="ellipsis", style="dim"))


class TrainProgress:
    """Context manager; `update` after every optimiser step."""

    def __init__(self, stage: int, total: int, *, enabled: bool, log_path: Path | None,
                 console: Console | None = None):
        self.stage, self.total, self.enabled, self.log_path = stage, total, enabled, log_path
        self._console = console
        self._progress: _TwoLineProgress | None = None
        self._task = None
        self._t0 = time.monotonic()
        self._last_step = 0

    def __enter__(self) -> "TrainProgress":
        if self.enabled:
            self._progress = _TwoLineProgress(
                TextColumn(f"[bold]stage {self.stage}[/]"), MofNCompleteColumn(), TextColumn("{task.fields[loss]}"),
                TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(), TextColumn("{task.fields[rate]}"),
                BarColumn(bar_width=12), console=self._console,
            )
            self._progress.__enter__()
            self._task = self._progress.add_task("train", total=self.total, loss="loss -", rate="")
        return self

    def __exit__(self, *exc) -> None:
        if self._progress is not None:
            self._progress.__exit__(*exc)

    def advance_to(self, step: int) -> None:
        self._last_step = step
        if self._progress is not None:
            self._progress.update(self._task, completed=step)

    def update(self, step: int, losses: dict[str, float], lr: float) -> None:
        elapsed = max(1e-9, time.monotonic() - self._t0)
        rate = (step - self._last_step) / elapsed
        if self._progress is not None:
            total = losses.get("total")
            self._progress.detail = format_terms(losses, lr)
            self._progress.update(self._task, completed=step, rate=f"{rate:.2f} it/s",
                                  loss="loss -" if total is None else f"loss {total:.3f}")
        if self.log_path is not None:
            line = {"stage": self.stage, "step": step, "lr": lr, "it_per_s": round(rate, 4), "time": time.time(), **losses}
            with open(self.log_path, "a") as f:
                f.write(json.dumps(line) + "\n")


def format_terms(losses: dict[str, float], lr: float) -> str:
    """The second line: the weighted Eq. 15 terms present, then the learning rate."""
    terms = " ".join(f"{k}={losses[k]:.3f}" for k in SHOWN_TERMS if k in losses)
    return f"{terms} lr={lr:.2e}".strip()
