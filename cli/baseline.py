"""`rctad baseline ego-mlp`: the ego-status planner baseline (no images) as a run directory."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rctad.cli import options
from rctad.cli.evaluate import PROTOCOL_OPTION, SUBSET_OPTION


def register(app: typer.Typer) -> None:
    app.command("baseline")(baseline_command)


def baseline_command(
    kind: str = typer.Argument("ego-mlp", help="ego-mlp: an MLP on past ego positions, velocity, acceleration and the command."),
    dataroot: Optional[str] = options.DATAROOT,
    version: Optional[str] = options.VERSION,
    train_split: Optional[str] = typer.Option(None, "--train-split", help="Split to fit on (default: the config's train split)."),
    split: Optional[str] = typer.Option(None, "--split", help="Split to plan and score (default: the config's val split)."),
    seed: int = typer.Option(0, "--seed"),
    steps: int = typer.Option(2000, "--steps", help="Full-batch Adam steps."),
    protocol: str = PROTOCOL_OPTION,
    out: Optional[str] = typer.Option(None, "--out", help="Run directory to write (default: the first free runs/ego_mlp[-N])."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing run at --out as a whole (without it, an existing run is refused)."),
    subset: Optional[str] = SUBSET_OPTION,
) -> None:
    """Fit a planner baseline that sees ego status only, write and score its plans (Table I row "ego status used")."""
    from rctad.baselines.run import BaselineRequest, run_ego_mlp
    from rctad.errors import UserError
    from rctad.evaluation.protocols import parse_protocols
    from rctad.evaluation.summary import format_metrics
    from rctad.utils.run_names import default_out
    from rctad.utils.rundir import hold_run_lock

    from rctad.evaluation.subsets import check_subset_name

    if kind != "ego-mlp":
        raise UserError(f"unknown baseline '{kind}'; the one baseline is 'ego-mlp'")
    out = out or str(default_out("ego_mlp"))
    hold_run_lock(out)   # before torch and the data: a second writer is refused at once
    req = BaselineRequest(out=Path(out), dataroot=dataroot, version=version, train_split=train_split, split=split,
                          seed=seed, steps=steps, protocols=parse_protocols(protocol),
                          subset=check_subset_name(subset), overwrite=overwrite)
    typer.echo(format_metrics(run_ego_mlp(req)))
    typer.echo(f"run directory: {out}")
