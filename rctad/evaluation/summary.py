"""Console summaries of metrics.json / robustness.json, and scoring of saved predictions."""
from __future__ import annotations

from pathlib import Path

from rctad.errors import UserError
from rctad.evaluation import tasks
from rctad.evaluation.results import dig
from rctad.utils.io import atomic_write_json


def _f(v, digits: int = 3) -> str:
    return "-" if v is None else f"{float(v):.{digits}f}"


def format_metrics(m: dict) -> str:
    """A few lines a person reads after `rctad eval`: the headline of every task of the task table
    (rctad/evaluation/tasks.py: each row's line, in its stage's order), protocol named, then RCA's."""
    lines = [task.summary_line(m.get(task.name)) for task in tasks.console_order()]
    lines.append(f"RCA        mean R {_f(dig(m, 'reliability', 'mean_R'))}  mean iters "
                 f"{_f(dig(m, 'reliability', 'mean_iters'), 2)}  routes {dig(m, 'reliability', 'routes') or {}}")
    from rctad.evaluation.protocols.summary import format_protocols
    return "\n".join(lines + format_protocols(m))


def format_robustness(r: dict) -> str:
    lines = []
    for metric, block in (r.get("metrics") or {}).items():
        if isinstance(block, dict):
            lines.append(f"{metric}: mRR {_f(block.get('mRR'))}  mCE {_f(block.get('mCE'))}")
    auroc = r.get("auroc") or {}
    if auroc:
        lines.append("AUROC of 1 - R_t: " + ", ".join(f"{k} {_f(v)}" for k, v in auroc.items()))
    return "\n".join(lines) or "no robustness numbers (only a clean run?)"


def _grid_of(pred_dir: Path) -> dict:
    """The BEV grid the segmentation predictions were made on (the GT masks are built on the same)."""
    import numpy as np

    from rctad.schemas.segmentation import read_archive
    path = pred_dir / "segmentation.npz"
    if not path.is_file():
        return {}
    grid = read_archive(path)[2]   # refused in one line unless it is a segmentation archive
    out = {"data.bev_hw": (int(grid[1]), int(grid[2]))}
    if np.isfinite(grid[0]):
        out["data.bev_range"] = float(grid[0])
    return out


def score_saved(predictions: str, dataroot: str | None, version: str, split: str, out: str | None,
                protocols: tuple = ("vad",), allow_missing: bool = False, subset: str | None = None) -> dict:
    from rctad.config import build_config
    from rctad.evaluation.scoring import score_predictions
    from rctad.pipeline import ensure_dataroot, split_records

    from rctad.utils.io import check_writable_file
    if out is not None:
        check_writable_file(out, "--out")   # before the scoring, not after it
    pred_dir = Path(predictions)
    if (pred_dir / "predictions").is_dir():
        pred_dir = pred_dir / "predictions"
    if not pred_dir.is_dir():
        raise UserError(f"predictions folder '{predictions}' does not exist; pass a run's predictions/ directory")
    sets = {"data.version": version, **({"data.dataroot": dataroot} if dataroot else {}), **_grid_of(pred_dir)}
    cfg = build_config("tiny", overrides=sets)
    cfg, root = ensure_dataroot(cfg, announce=True)
    records = split_records(cfg, root, split)
    metrics = score_predictions(pred_dir, records, root, version, split, protocols=protocols,
                                allow_missing=allow_missing, subset=subset)
    if out:
        atomic_write_json(Path(out), metrics)
    return metrics
