"""`rctad baseline ego-mlp`: fit the ego-status MLP on the train split, write its plans for the eval
split as a run directory (predictions/planning.jsonl, metrics.json) that `rctad report` reads. The run
is one unit, as an eval's: a set of one condition written into `out` itself
(`rctad.evaluation.conditions`: staged, locked, an existing run refused unless `overwrite`)."""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from rctad.evaluation.conditions import Condition, run_conditions


@dataclass
class BaselineRequest:
    out: Path
    dataroot: str | None = None
    version: str | None = None
    train_split: str | None = None
    split: str | None = None
    seed: int = 0
    steps: int = 2000
    protocols: tuple = ("vad",)
    subset: str | None = None        # planning also on a frame subset (rctad.evaluation.subsets)
    overwrite: bool = False          # replace an existing run at `out` as a whole (else it is refused)


def run_ego_mlp(req: BaselineRequest) -> dict:
    """Fit, plan and score into `req.out`, staged under its lock; the folder is checked before any work
    (a file, another live writer, an existing run without `req.overwrite`; rctad.utils.rundir)."""
    from rctad.utils.io import check_writable_dir
    check_writable_dir(Path(req.out), "--out")
    return run_conditions(req.out, [Condition("ego-mlp", lambda folder: _run_ego_mlp(req, folder), dir="")],
                          lambda metrics: {"metrics.json": metrics["ego-mlp"]}, overwrite=req.overwrite)["metrics.json"]


def _run_ego_mlp(req: BaselineRequest, folder: Path) -> dict:
    """The run into `folder` (the staging folder of `req.out`): predictions/ written, the metrics returned."""
    import torch
    from rctad.baselines import ego_mlp
    from rctad.config import build_config
    from rctad.evaluation.scoring import score_predictions
    from rctad.evaluation.results import RunMetrics
    from rctad.pipeline import ensure_dataroot, split_records

    t0 = time.monotonic()
    sets = {k: v for k, v in (("data.dataroot", req.dataroot), ("data.version", req.version)) if v}
    cfg = build_config("tiny", overrides=sets)
    cfg, root = ensure_dataroot(cfg, announce=True)
    train_split, split = req.train_split or cfg.data.train_split, req.split or cfg.data.val_split
    threads = torch.get_num_threads()   # the MLP fits on one thread; a caller (the demo) goes on with its own
    torch.set_num_threads(1)
    try:
        net = ego_mlp.fit(split_records(cfg, root, train_split), steps=req.steps, seed=req.seed)
    finally:
        torch.set_num_threads(threads)
    records = split_records(cfg, root, split)
    out = Path(req.out)
    (folder / "predictions").mkdir(parents=True, exist_ok=True)
    ego_mlp.write_plans(folder / "predictions" / "planning.jsonl", ego_mlp.predict(net, records), records)
    metrics = RunMetrics.from_dict(score_predictions(folder / "predictions", records, root, cfg.data.version, split,
                                                     ego_status_input=True, protocols=req.protocols,
                                                     subset=req.subset))
    metrics.planning.planner_inputs = ego_mlp.INPUTS
    metrics.run = {"name": out.name, "preset": "ego-mlp", "backbone": "none (no images)",
                      "version": cfg.data.version, "split": split, "train_split": train_split, "seed": req.seed,
                      "steps": req.steps, "dataroot": str(Path(root).resolve()), "wall_s": round(time.monotonic() - t0, 2)}
    return metrics.to_dict()
