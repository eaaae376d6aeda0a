"""The name of a run directory when none is given: `rctad eval`, `rctad ablate` and `rctad baseline`
without `--out` never write into an existing run; each takes the first free name of
runs/KIND[-CORRUPTION], -2, -3, ... and says which. (How a run directory is written, staged and locked: `rundir.py`.)"""
from __future__ import annotations

import re
from pathlib import Path

RUNS_ROOT = Path("runs")


def default_out(kind: str, corrupt: str | None = None, root: Path = RUNS_ROOT) -> Path:
    """runs/eval, runs/eval-blur, runs/ablate, ...: the first of NAME, NAME-2, NAME-3, ... that does not exist."""
    name = kind if not corrupt else f"{kind}-{re.sub(r'[^A-Za-z0-9_.]+', '_', corrupt)}"
    candidate, k = root / name, 2
    while candidate.exists():
        candidate, k = root / f"{name}-{k}", k + 1
    return candidate
