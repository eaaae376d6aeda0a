"""Read a run's saved predictions (docs/interfaces.md section 3), keyed by sample token."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rctad.config import COMMANDS, MAP_CLASSES


def read_jsonl(path: Path) -> dict[str, dict]:
    """planning.jsonl / motion.jsonl / mapping.jsonl -> {sample_token: record}; {} when absent."""
    if not path.is_file():
        return {}
    out = {}
    for line in path.read_text().splitlines():
        if line.strip():
            rec = json.loads(line)
            out[rec["sample_token"]] = rec
    return out


def read_submission(path: Path) -> dict[str, list[dict]]:
    """detection.json / tracking.json (devkit format, global frame) -> {sample_token: [box]}."""
    if not path.is_file():
        return {}
    return json.loads(path.read_text()).get("results", {})


def read_segmentation(path: Path) -> tuple[dict[str, np.ndarray], tuple[float, int, int]] | None:
    """segmentation.npz -> ({token: (6, Hb, Wb) uint8}, (range, H, W)), or None when absent."""
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as npz:
        tokens = [str(t) for t in npz["tokens"]]
        pred = npz["pred"]          # (S, 6, Hb, Wb)
        grid = tuple(float(v) for v in npz["grid"])
    return {t: pred[i] for i, t in enumerate(tokens)}, (grid[0], int(grid[1]), int(grid[2]))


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
