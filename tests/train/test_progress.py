"""The training progress line: step N / total, elapsed, ETA and the total loss survive a narrow terminal;
the per-term breakdown is a second line and, in full, metrics.jsonl."""
from __future__ import annotations

import io
import json

from rich.console import Console

from rctad.train.progress import TrainProgress

LOSSES = {"total": 8.733, "det": 2.133, "heatmap": 1.661, "seg": 1.003, "map": 0.700, "mem": 0.0,
          "plan": 1.25, "motion": 0.5, "det_cls": 0.4}


def _render(width: int, tmp_path) -> list[str]:
    console = Console(width=width, file=io.StringIO(), record=True, color_system=None)
    with TrainProgress(1, 480, enabled=True, log_path=tmp_path / "metrics.jsonl", console=console) as progress:
        progress.update(12, LOSSES, 1e-5)
    return [line for line in console.export_text().splitlines() if line.strip()]


def test_first_line_keeps_step_total_elapsed_eta_and_total_loss_at_80_columns(tmp_path):
    first = _render(80, tmp_path)[0]
    assert "stage 1" in first and "12/480" in first and "loss 8.733" in first
    assert "ETA" in first and "0:00:0" in first, first          # elapsed (and remaining) times
    assert "det=" not in first, "the breakdown belongs to the second line"


def test_second_line_holds_the_breakdown_and_is_cut_not_wrapped(tmp_path):
    wide = _render(160, tmp_path)
    assert len(wide) == 2 and "det=2.133" in wide[1] and "lr=1.00e-05" in wide[1]
    narrow = _render(40, tmp_path)
    assert len(narrow[-1]) <= 40 and not any("lr=" in line for line in narrow[:-1])


def test_metrics_jsonl_keeps_every_term(tmp_path):
    _render(80, tmp_path)
    line = json.loads((tmp_path / "metrics.jsonl").read_text().splitlines()[0])
    assert line["step"] == 12 and line["stage"] == 1 and line["det_cls"] == 0.4 and line["total"] == 8.733
