"""`rctad show`: a picture of one sample (six cameras with GT boxes, BEV panel) to PNG."""
from __future__ import annotations

from typing import Optional

import typer

from rctad.cli import options


def register(app: typer.Typer) -> None:
    app.command("show")(show)


def show(
    sample: str = typer.Option("0", "--sample", help="Index in the split (0, 1, ...) or a sample token."),
    out: str = typer.Option("sample.png", "--out", help="PNG file to write."),
    split: Optional[str] = typer.Option(None, "--split", help="Split to look in (default: the preset's val split)."),
    dataroot: Optional[str] = options.DATAROOT,
    version: Optional[str] = options.VERSION,
    preset: str = options.PRESET,
    config: Optional[str] = options.CONFIG,
    overrides: Optional[list[str]] = options.SET,
) -> None:
    """Draw the GT of one sample: projected 3D boxes in the six cameras, map layers, boxes, ego future, command."""
    from rctad.data.build import load_records
    from rctad.data.visualize import find_record, render_sample
    from rctad.model.params import grid_of
    from rctad.pipeline import ensure_dataroot

    cfg = options.make_config(preset, config, overrides, dataroot, version)
    cfg, root = ensure_dataroot(cfg, announce=True)
    records = load_records(root, cfg.data.version, split or cfg.data.val_split, cfg.data)
    from rctad.synth.event_table import read_event_table
    rec = find_record(records, sample)
    events = {r["sample_token"]: r for r in read_event_table(root, cfg.data.version) or []}
    path = render_sample(rec, root, out, grid=grid_of(cfg), event=events.get(rec.token))
    typer.echo(f"wrote {path} ({rec.scene_name} #{rec.index_in_scene}, sample {rec.token})")
