"""Options shared by several commands, and the one place that turns them into a Config."""
from __future__ import annotations

from typing import Optional

import typer

from rctad.config import Config, build_config, parse_sets
from rctad.zoo import DEFAULT_SHIPPED, DEFAULT_TRAIN_CHECKPOINT

PRESET = typer.Option("tiny", "--preset", "-p", help="Model preset: tiny (CPU), t (RCT-AD-T), l (RCT-AD-L).")
CONFIG = typer.Option(None, "--config", help="TOML file of overrides ([section] key = value).")
SET = typer.Option(None, "--set", help="Override one key, e.g. --set rca.tau=0.75 (repeatable).")
DATAROOT = typer.Option(None, "--dataroot", help="nuScenes dataroot; default: the embedded synthetic set (written if absent).")
VERSION = typer.Option(None, "--version", help="nuScenes version folder, e.g. v1.0-mini or v1.0-trainval.")
CHECKPOINT = typer.Option(None, "--checkpoint", "-c", help=(  # the forms zoo.resolve_checkpoint takes
    f"A final.pt written by `rctad train`, or a shipped model's name (`rctad models`); default: "
    f"{DEFAULT_TRAIN_CHECKPOINT} if it exists, else the shipped '{DEFAULT_SHIPPED}'."))


def make_config(preset: str, config: Optional[str], overrides: Optional[list[str]],
                dataroot: Optional[str] = None, version: Optional[str] = None, **extra: object) -> Config:
    """Preset -> TOML -> --set, then the explicit command-line flags (which win)."""
    sets: dict[str, object] = dict(parse_sets(overrides))
    flags = {"data.dataroot": dataroot or None, "data.version": version or None, **extra}
    for key, value in flags.items():
        if value is not None:
            sets.pop(key, None)
            sets[key] = value
    return build_config(preset, config, sets)
