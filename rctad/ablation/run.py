"""`rctad ablate`: each variant of `rctad.ablation.variants` evaluated (and, for learned switches with
`retrain`, trained) into its own run directory under one parent, summarised in ablation.json."""
from __future__ import annotations

import dataclasses
from pathlib import Path

from rctad.ablation.variants import Variant
from rctad.evaluation.conditions import Condition, run_conditions
from rctad.evaluation.results import RunMetrics
from rctad.evaluation.request import EvalRequest
from rctad.evaluation.runner import evaluate_later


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

    check_request(base)
    parts = [(v, *_variant(base, v, retrain, train_fn, reuse, is_main)) for v in variants]
    by_name = {v.name: v for v in variants}

    def summaries(metrics: dict) -> dict:   # scorings queued in an overlapped_scoring() block
        return {"ablation.json": {"checkpoint": str(base.checkpoint),
                                  "variants": [row(metrics[v.name]) for v, _, row in parts]}}

    return run_conditions(Path(base.out), [Condition(v.name, run) for v, run, _ in parts], summaries,
                          overwrite=base.overwrite, is_main=is_main,
                          on_condition=None if on_variant is None else lambda name: on_variant(by_name[name])
                          )["ablation.json"]   # the ablation is one unit


def _variant(base: EvalRequest, v: Variant, retrain: bool, train_fn, reuse: dict[str, Path] | None, is_main: bool):
    """How one variant is run into its folder (retrained, reused or evaluated): (run(folder) -> the metrics
    or their future, its row of ablation.json as a function of the metrics)."""
    how = "inference-time switch"
    if v.learned:
        how = "retrained" if retrain and train_fn is not None else "inference-time removal (not retrained)"
    if reuse and v.name in reuse:
        how = f"{how}; reused {reuse[v.name]}"

    def run(folder: Path):
        checkpoint = base.checkpoint
        if v.learned and retrain and train_fn is not None:
            checkpoint = train_fn(dict(v.overrides), folder / "train")
        if reuse and v.name in reuse:
            return _copy_run(Path(reuse[v.name]), folder) if is_main else {}
        return evaluate_later(dataclasses.replace(base, checkpoint=checkpoint, out=folder,
                                                  name=f"{Path(base.out).name}/{v.name}",
                                                  overrides={**base.overrides, **v.overrides}))

    def row(values: dict) -> dict:
        record = RunMetrics.from_dict(values)
        return {"variant": v.name, "table": v.table, "description": v.description, "how": how,
                "overrides": {k: list(x) if isinstance(x, tuple) else x for k, x in v.overrides.items()},
                "dir": v.name,
                "NDS": record.nds, "mAP": record.map}
    return run, row


def format_summary(summary: dict) -> str:
    """One line per variant of an ablation.json summary: name, NDS and how it was obtained."""
    lines = []
    for row in summary["variants"]:
        nds = "-" if row["NDS"] is None else f"{row['NDS']:.3f}"
        lines.append(f"  {row['variant']:<16} NDS {nds}  ({row['how']})")
    return "\n".join(lines)
