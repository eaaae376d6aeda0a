"""A run's saved predictions (docs/interfaces.md section 3) keyed by sample token, for the figures.

Every file is parsed and checked by its one reader in `rctad.evaluation.predictions` (the one `rctad
score` uses); here an absent file is empty (or None) and the rows are keyed by sample token."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from rctad.config import COMMANDS, MAP_CLASSES
from rctad.evaluation import predictions


def jsonl_by_token(path: Path) -> dict[str, dict]:
    """planning.jsonl / motion.jsonl / mapping.jsonl -> {sample_token: record}; {} when absent."""
    if not path.is_file():
        return {}
    return {row["sample_token"]: row for row in predictions.read_jsonl(path)}


def submission_results(path: Path) -> dict[str, list[dict]]:
    """detection.json / tracking.json (devkit format, global frame) -> {sample_token: [box]}; {} when absent."""
    if not path.is_file():
        return {}
    return predictions.read_json(path)["results"]


def segmentation_by_token(path: Path) -> tuple[dict[str, np.ndarray], tuple[float, int, int]] | None:
    """segmentation.npz -> ({token: (6, Hb, Wb) uint8}, (range, H, W)), or None when absent."""
    if not path.is_file():
        return None
    tokens, pred, grid = predictions.read_segmentation(path)   # pred (S, 6, Hb, Wb)
    return {t: pred[i] for i, t in enumerate(tokens)}, (float(grid[0]), int(grid[1]), int(grid[2]))


def plans_by_command(record: dict) -> dict[str, np.ndarray]:
    """`plans_per_command` as {command name: (6, 2)}; accepts a list in COMMANDS order or a dict."""
    plans = record.get("plans_per_command")
    if isinstance(plans, dict):
        return {str(k): np.asarray(v, dtype=float) for k, v in plans.items()}
    if isinstance(plans, list):
        return {COMMANDS[i]: np.asarray(p, dtype=float) for i, p in enumerate(plans[: len(COMMANDS)])}
    return {}


def command_name(command) -> str:
    """A command index (COMMANDS order) or name -> its name."""
    if isinstance(command, int) and 0 <= command < len(COMMANDS):
        return COMMANDS[command]
    return str(command)


def map_label(label) -> str:
    """A map polyline label (index into MAP_CLASSES or a name) -> its name."""
    if isinstance(label, int) and 0 <= label < len(MAP_CLASSES):
        return MAP_CLASSES[label]
    return str(label)
