"""What the user sees while training: a rich progress bar (stage, step, loss terms, lr, it/s, ETA)
and a JSONL metrics log in the run directory (one line per step)."""
from __future__ import annotations

import json
import time
from pathlib import Path

from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

SHOWN_TERMS = ("total", "det", "heatmap", "seg", "map", "motion", "plan", "mem")


class TrainProgress:
    """Context manager; `update` after every optimiser step."""

    def __init__(self, stage: int, total: int, *, enabled: bool, log_path: Path | None):
        self.stage, self.total, self.enabled, self.log_path = stage, total, enabled, log_path
        self._progress = None
        self._task = None
        self._t0 = time.monotonic()
        self._last_step = 0

    def __enter__(self) -> "TrainProgress":
        if self.enabled:
            self._progress = Progress(
                TextColumn(f"[bold]stage {self.stage}[/]"), BarColumn(), MofNCompleteColumn(),
                TextColumn("{task.fields[terms]}"), TextColumn("{task.fields[rate]}"),
                TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
            )
            self._progress.__enter__()
            self._task = self._progress.add_task("train", total=self.total, terms="", rate="")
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
        rate = (step - self._last_step_at_start()) / elapsed
        if self._progress is not None:
            terms = " ".join(f"{k}={losses[k]:.3f}" for k in SHOWN_TERMS if k in losses)
            self._progress.update(self._task, completed=step, terms=f"{terms} lr={lr:.2e}", rate=f"{rate:.2f} it/s")
        if self.log_path is not None:
            line = {"stage": self.stage, "step": step, "lr": lr, "it_per_s": round(rate, 4), "time": time.time(), **losses}
            with open(self.log_path, "a") as f:
                f.write(json.dumps(line) + "\n")

    def _last_step_at_start(self) -> int:
        return self._last_step
