"""`rctad drive`: a planner in closed loop on NeuroNCAP-style scenarios of the synthetic world
(rctad/closedloop/, docs/closed-loop.md)."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rctad.cli import options


def register(app: typer.Typer) -> None:
    app.command("drive")(drive_command)


def drive_command(
    checkpoint: Optional[str] = typer.Option(None, "--checkpoint", "-c", help="A final.pt or a shipped model's name (`rctad models`)."),
    expert: bool = typer.Option(False, "--expert", help="Drive the world's own reacting driver (IDM, privileged)."),
    baseline: Optional[str] = typer.Option(None, "--baseline", help="constant-velocity | ego-mlp (ego-mlp needs --dataroot)."),
    scenarios: str = typer.Option("neuroncap", "--scenarios", help="'neuroncap' (shipped) or a scenario .json file."),
    only: Optional[str] = typer.Option(None, "--only", help="Comma list of scenario names or types (stationary, frontal, side)."),
    seeds: Optional[int] = typer.Option(None, "--seeds", help="Permutations per scenario (default: the file's)."),
    rca: Optional[str] = typer.Option(None, "--rca", help="on | off: the checkpoint's routing (default: as trained)."),
    corrupt: Optional[str] = typer.Option(None, "--corrupt", help="One corruption type (as `rctad eval --corrupt`)."),
    severity: Optional[str] = typer.Option(None, "--severity", help="One severity 1..5 (default 3)."),
    frames: str = typer.Option("all", "--frames", help="all | a fraction like 0.3 | bursts:L:M."),
    cameras: str = typer.Option("all", "--cameras", help="all | CAM_A,CAM_B | k:N."),
    seed: int = typer.Option(0, "--seed", help="Seed of the corruption schedule (and of the ego MLP's fit)."),
    dataroot: Optional[str] = options.DATAROOT,
    version: Optional[str] = options.VERSION,
    out: str = typer.Option(..., "--out", help="Run directory to write."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing run at --out."),
) -> None:
    """Drive a checkpoint, the expert or a baseline in closed loop; write summary.json (NeuroNCAP score)."""
    from rctad.closedloop.run import DriveRequest, run_drive
    from rctad.closedloop.summary_text import format_summary, planner_choice, rca_switch
    from rctad.utils.rundir import hold_run_lock

    planner, ckpt = planner_choice(checkpoint, expert, baseline)
    req = DriveRequest(planner=planner, out=Path(out), scenarios=scenarios, only=only, seeds=seeds,
                       checkpoint=ckpt, rca=rca_switch(rca), corrupt=corrupt, severity=severity, frames=frames,
                       cameras=cameras, corruption_seed=seed, dataroot=dataroot, version=version,
                       overwrite=overwrite)
    from rctad.closedloop.run import check_request
    check_request(req)           # every refusal before torch or a model loads
    hold_run_lock(out)
    summary = run_drive(req, announce=typer.echo)
    typer.echo(format_summary(summary))
    typer.echo(f"run directory: {out}")
