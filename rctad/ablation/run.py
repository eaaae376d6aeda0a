"""`rctad ablate`: each variant of `rctad.ablation.variants` evaluated (and, for learned switches with
`retrain`, trained) into its own run directory under one parent, summarised in ablation.json."""
from __future__ import annotations

import dataclasses
from pathlib import Path

from rctad.ablation.variants import Variant
from rctad.evaluation.results import RunMetrics
from rctad.evaluation.request import EvalRequest
from rctad.evaluation.runner import evaluate_later
from rctad.utils.io import atomic_write_json


def _copy_run(src: Path, dst: Path) -> dict:
    import json
    import shutil
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(src, dst)
    return json.loads((dst / "metrics.json").read_text())


def run_ablation(base: EvalRequest, variants: list[Variant], *, retrain: bool = False, train_fn=None,
                 on_variant=None, reuse: dict[str, Path] | None = None) -> dict:
    """Evaluate every variant into `base.out/<variant>`; learned variants are retrained first when
    `retrain` (with `train_fn(overrides, run_dir) -> checkpoint`), else evaluated on the shared
    checkpoint and marked "inference-time removal". `reuse` maps a variant name to a run directory
    already evaluated with exactly that variant's settings (same checkpoint, switches, corruption and
    seed): it is copied instead of evaluated again, and the summary says so. Under torchrun rank 0 alone
    copies and writes; every rank returns the same summary."""
    from rctad.data.nusc import shared_tables
    from rctad.runtime.encoder_cache import shared_encoder_outputs
    from rctad.runtime.distributed import session

    with session(base.device) as info, shared_encoder_outputs(), shared_tables():   # one condition, many variants
        return _run_ablation(base, variants, retrain, train_fn, on_variant, reuse, info.is_main)


def _run_ablation(base: EvalRequest, variants: list[Variant], retrain: bool, train_fn, on_variant,
                  reuse: dict[str, Path] | None, is_main: bool) -> dict:
    from rctad.evaluation.runner import check_request
    from rctad.utils.rundir import run_directory

    check_request(base)
    with run_directory(Path(base.out), base.overwrite, enabled=is_main) as staged:   # the ablation is one unit
        pending = [_variant_row(base, v, staged, retrain, train_fn, on_variant, reuse, is_main) for v in variants]
        rows = [row(metrics.result()) for row, metrics in pending]   # scorings queued in an overlapped_scoring() block
        summary = {"checkpoint": str(base.checkpoint), "variants": rows}
        if is_main:
            atomic_write_json(staged / "ablation.json", summary)
    return summary


def _variant_row(base: EvalRequest, v: Variant, out: Path, retrain: bool, train_fn, on_variant,
                 reuse: dict[str, Path] | None, is_main: bool):
    """Evaluate (or retrain, or reuse) one variant into out / v.name: (its row of ablation.json as a
    function of the metrics, the future of those metrics)."""
    from rctad.evaluation.overlap import done
    if on_variant is not None and is_main:
        on_variant(v)
    checkpoint, how = base.checkpoint, "inference-time switch"
    if v.learned:
        if retrain and train_fn is not None:
            checkpoint, how = train_fn(dict(v.overrides), out / v.name / "train"), "retrained"
        else:
            how = "inference-time removal (not retrained)"
    req = dataclasses.replace(base, checkpoint=checkpoint, out=out / v.name, name=f"{Path(base.out).name}/{v.name}",
                              overrides={**base.overrides, **v.overrides})
    if reuse and v.name in reuse:
        metrics = done(_copy_run(Path(reuse[v.name]), out / v.name) if is_main else {})
        how = f"{how}; reused {reuse[v.name]}"
    else:
        metrics = evaluate_later(req)

    def row(values: dict) -> dict:
        record = RunMetrics.from_dict(values)
        return {"variant": v.name, "table": v.table, "description": v.description, "how": how,
                "overrides": {k: list(x) if isinstance(x, tuple) else x for k, x in v.overrides.items()},
                "dir": v.name,
                "NDS": record.nds, "mAP": record.map}
    return row, metrics


def format_summary(summary: dict) -> str:
    """One line per variant of an ablation.json summary: name, NDS and how it was obtained."""
    lines = []
    for row in summary["variants"]:
        nds = "-" if row["NDS"] is None else f"{row['NDS']:.3f}"
        lines.append(f"  {row['variant']:<16} NDS {nds}  ({row['how']})")
    return "\n".join(lines)
