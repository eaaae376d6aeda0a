"""`rctad train`: two-stage training, one process or many under torchrun."""
from __future__ import annotations

from typing import Optional

import typer

from rctad.cli import options


def register(app: typer.Typer) -> None:
    app.command("train")(train)


def train(
    preset: str = options.PRESET,
    config: Optional[str] = options.CONFIG,
    overrides: Optional[list[str]] = options.SET,
    dataroot: Optional[str] = options.DATAROOT,
    version: Optional[str] = options.VERSION,
    out: str = typer.Option("runs/train", "--out", help="Run directory (checkpoints, metrics.jsonl, summary.json)."),
    stage: Optional[int] = typer.Option(None, "--stage", help="0: both stages (default), 1: perception only, 2: end to end."),
    resume: bool = typer.Option(False, "--resume", help="Continue from <out>/last.pt exactly where it stopped."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace the training run already in --out."),
    max_steps: Optional[int] = typer.Option(None, "--max-steps", help="Cap on optimiser steps per stage."),
    time_budget: Optional[float] = typer.Option(None, "--time-budget", help="Wall-clock budget in seconds for the whole run."),
    pretrained: Optional[str] = typer.Option(None, "--pretrained", help="Local torchvision-format ResNet weights (.pth)."),
    init_from: Optional[str] = typer.Option(None, "--init-from", help="Start from these weights, e.g. <run>/stage1.pt with --stage 2."),
    device: str = typer.Option("auto", "--device", help="auto, cpu or cuda."),
) -> None:
    """Train RCT-AD (stage 1 perception, then stage 2 end to end). Under torchrun each rank plays its own scenes."""
    from rctad.utils.rundir import hold_run_lock

    hold_run_lock(out)   # before torch and the data: a second writer is refused at once
    from rctad.train.loop import train as run_training

    cfg = options.make_config(preset, config, overrides, dataroot, version,
                              **{"train.stage": stage, "model.pretrained": pretrained, "train.init_from": init_from})
    result = run_training(cfg, out, resume=resume, overwrite=overwrite, max_steps=max_steps, time_budget_s=time_budget, device=device)
    if result.final_checkpoint is not None:
        stages = ", ".join(f"stage {s.stage}: {s.step}/{s.total} steps" + (f" (stopped by {s.stopped_by})" if s.stopped_by else "") for s in result.stages)
        typer.echo(f"trained in {result.wall_s:.0f} s ({stages}); checkpoint: {result.final_checkpoint}")
