"""`rctad baseline ego-mlp`: fit the ego-status MLP on the train split, write its plans for the eval
split as a run directory (predictions/planning.jsonl, metrics.json) that `rctad report` reads."""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from rctad.utils.io import atomic_write_json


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


def run_ego_mlp(req: BaselineRequest) -> dict:
    """Fit, plan and score under `req.out`'s lock (taken before any work; rctad.utils.rundir)."""
    from rctad.utils.io import check_writable_dir
    from rctad.utils.rundir import exclusive_writer
    check_writable_dir(Path(req.out), "--out")
    with exclusive_writer(Path(req.out)):
        return _run_ego_mlp(req)


def _run_ego_mlp(req: BaselineRequest) -> dict:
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
    torch.set_num_threads(1)
    net = ego_mlp.fit(split_records(cfg, root, train_split), steps=req.steps, seed=req.seed)
    records = split_records(cfg, root, split)
    out = Path(req.out)
    (out / "predictions").mkdir(parents=True, exist_ok=True)
    ego_mlp.write_plans(out / "predictions" / "planning.jsonl", ego_mlp.predict(net, records), records)
    metrics = RunMetrics.from_dict(score_predictions(out / "predictions", records, root, cfg.data.version, split,
                                                     ego_status_input=True, protocols=req.protocols,
                                                     subset=req.subset))
    metrics.planning["planner_inputs"] = ego_mlp.INPUTS
    metrics.run = {"name": out.name, "preset": "ego-mlp", "backbone": "none (no images)",
                      "version": cfg.data.version, "split": split, "train_split": train_split, "seed": req.seed,
                      "steps": req.steps, "dataroot": str(Path(root).resolve()), "wall_s": round(time.monotonic() - t0, 2)}
    atomic_write_json(out / "metrics.json", metrics.to_dict())
    return metrics.to_dict()
