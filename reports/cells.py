"""Building blocks shared by the table builders.

A table is a pandas DataFrame (one row per run, None where a value is missing or not applicable)
whose `attrs` carry what the markdown prints around it: `title`, `caption`, `formats` (column ->
format spec), `protocols`, `data` and `notes`.
"""
from __future__ import annotations

from collections import defaultdict
from typing import Any, Iterable

import pandas as pd

from rctad.evaluation.results import dig
from rctad.reports.runs import Run

TICK = {True: "✓", False: "×"}


class Missing:
    """Collects, per run, the metric keys it lacks; `notes()` turns them into one line per run."""

    def __init__(self) -> None:
        self._keys: dict[str, list[str]] = defaultdict(list)
        self._missing_runs: list[str] = []

    def value(self, run: Run, section: str, *keys: str, scale: float = 1.0) -> float | None:
        """`metrics[section][keys...] * scale`, or None (recorded) where the run lacks it."""
        if run.missing:
            if run.label not in self._missing_runs:
                self._missing_runs.append(run.label)
            return None
        v = dig(run.metrics, section, *keys)
        if v is None or isinstance(v, (dict, list, str, bool)) or v != v:  # v != v: NaN
            self._keys[run.label].append(".".join((section,) + keys))
            return None
        return float(v) * scale

    def notes(self) -> list[str]:
        out = [f"run '{name}' is missing: its row shows '-'" for name in self._missing_runs]
        for name, keys in self._keys.items():
            sections = _collapse(keys)
            out.append(f"run '{name}' has no {', '.join(sections)} in metrics.json: shown as '-'")
        return out


def _collapse(keys: list[str]) -> list[str]:
    """['planning.L2.1s', 'planning.L2.2s'] -> ['planning.L2.{1s,2s}'] to keep notes short."""
    by_head: dict[str, list[str]] = defaultdict(list)
    for key in keys:
        head, _, tail = key.rpartition(".")
        by_head[head].append(tail)
    return [f"{h}.{t[0]}" if len(t) == 1 else f"{h}.{{{','.join(t)}}}" for h, t in by_head.items()]


def tick(flag: bool | None) -> str | None:
    return TICK.get(flag) if flag is not None else None


def protocols(runs: Iterable[Run], *sections: str, with_runs: bool = True) -> list[str]:
    """Distinct `metrics[section].protocol` strings, each with the runs that used it."""
    seen: dict[str, list[str]] = defaultdict(list)
    for run in runs:
        for section in sections:
            text = dig(run.metrics, section, "protocol")
            if text:
                seen[f"{section}: {text}"].append(run.label)
    return [f"{p} (runs: {', '.join(names)})" if with_runs else p for p, names in seen.items()]


def corruption_text(c: dict | None) -> str:
    """metrics.json run.corruption as a phrase: 'clean' or 'motion_blur s3 (frames bursts:2:4, cameras all)'."""
    if not c:
        return "clean"
    where = ", ".join(f"{k} {c[k]}" for k in ("frames", "cameras") if c.get(k) not in (None, ""))
    return f"{c.get('type')} s{c.get('severity')}" + (f" ({where})" if where else "")


def data_lines(runs: Iterable[Run], with_runs: bool = True, corruption: bool = True) -> list[str]:
    """Distinct (version, split, dataroot[, corruption]) of the runs: the dataset line under each table.
    With `corruption`, a run evaluated under a corruption schedule says so (its numbers are not clean)."""
    seen: dict[str, list[str]] = defaultdict(list)
    for run in runs:
        if run.missing or not (run.version or run.split):
            continue
        root = run.dataroot or "embedded synthetic set"
        text = f"{run.version or '?'} / split {run.split or '?'} at {root}"
        if corruption and run.corruption:
            text += f", corrupted: {corruption_text(run.corruption)}"
        seen[text].append(run.label)
    return [f"{d} (runs: {', '.join(names)})" if with_runs else d for d, names in seen.items()]


def grouped(notes: dict[str, list[str]]) -> list[str]:
    """{text: [run labels]} -> one note per text naming its runs."""
    return [f"{text} (runs: {', '.join(names)})" for text, names in notes.items()]


def finish(rows: list[dict[str, Any]], columns: list[str], *, title: str, caption: str,
           formats: dict[str, str], runs: list[Run], sections: tuple[str, ...],
           notes: list[str]) -> pd.DataFrame:
    """Assemble the DataFrame of one table and attach what is printed around it."""
    df = pd.DataFrame(rows, columns=columns, dtype=object)
    df = df.where(pd.notna(df), None)
    if not rows:
        notes = notes + ["no run given has this table's metrics"]
    df.attrs.update(title=title, caption=caption, formats=formats, notes=notes,
                    protocols=protocols(runs, *sections), data=data_lines(runs))
    return df


def head(run: Run) -> dict[str, Any]:
    """The two label columns every paper table starts with."""
    return {"Method": run.label, "Backbone": run.backbone}
