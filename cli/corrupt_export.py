"""`rctad corrupt export`: write a corrupted nuScenes-C-layout copy of a split (library:
`rctad.corrupt_export`), with a rich progress bar."""
from __future__ import annotations

from typing import Optional

import typer


def register(group: typer.Typer) -> None:
    group.command("export")(export_command)


def export_command(
    out: str = typer.Option(..., "--out", help="Folder to write <Type>/<severity>/<CAM_X>/ into (outside the dataroot)."),
    type_: str = typer.Option(..., "--type", help="nuScenes-C type (CameraCrash, FrameLost, MotionBlur, ColorQuant, "
                                                 "Brightness, LowLight, Fog, Snow), 'nuscenes-c' for all 8, or one of our types / families."),
    severity: str = typer.Option("all", "--severity", help="easy | mid | hard | all (nuScenes-C types); 1..5 | ramp:A:B | all (ours)."),
    dataroot: Optional[str] = typer.Option(None, "--dataroot", help="nuScenes dataroot; default: the embedded synthetic set."),
    version: Optional[str] = typer.Option(None, "--version", help="Version folder (default v1.0-mini)."),
    split: Optional[str] = typer.Option(None, "--split", help="Split whose key frames are exported (default mini_val)."),
    frames: str = typer.Option("all", "--frames", help="Our types only: all | a fraction like 0.3 | bursts:L:M."),
    cameras: str = typer.Option("all", "--cameras", help="Our types only: all | CAM_FRONT,CAM_BACK | k:N."),
    seed: int = typer.Option(0, "--seed", help="Seed of every random draw (non-negative)."),
) -> None:
    """Export corrupted camera key frames of a split in nuScenes-C's folder layout, with a manifest."""
    from rctad.utils.rundir import hold_run_lock

    hold_run_lock(out)   # before the data: a second writer is refused at once
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from rctad.corrupt_export import ExportRequest, run_export

    req = ExportRequest(dataroot=dataroot, version=version, split=split, out=out, type=type_, severity=severity,
                        frames=frames, cameras=cameras, seed=seed)
    with Progress(TextColumn("exporting"), BarColumn(), MofNCompleteColumn(), TextColumn("images"),
                  TimeRemainingColumn()) as bar:
        task = bar.add_task("export", total=None)
        folders = run_export(req, on_start=lambda n: bar.update(task, total=n),
                             progress=lambda n: bar.advance(task, n))
    for folder in folders:
        typer.echo(f"wrote {folder}")
