"""`rctad demo`: the embedded default end to end (data, train, eval grid, ablations, report)."""
from __future__ import annotations

from typing import Optional

import typer

from rctad.cli import options
from rctad.config import parse_sets


def register(app: typer.Typer) -> None:
    app.command("demo")(demo)


def demo(
    quick: bool = typer.Option(False, "--quick", help="A few minutes: tiny budgets everywhere (numbers of an under-trained model)."),
    dataroot: Optional[str] = options.DATAROOT,
    overrides: Optional[list[str]] = options.SET,
    model: Optional[str] = typer.Option(None, "--model", help="A shipped model's name (`rctad models`) or a final.pt to evaluate (default: the shipped tiny-synth-2; with --quick, or where no model is shipped, the demo's own short training run)."),
    out: str = typer.Option("runs/demo", "--out", help="Where the runs and the report go."),
    device: str = typer.Option("auto", "--device"),
) -> None:
    """Synthetic set (if absent) -> short training run -> shipped model: clean + corruption grid (RCA on/off) -> ablations -> report."""
    from rctad.demo import run_demo

    report = run_demo(out, quick=quick, dataroot=dataroot, overrides=parse_sets(overrides), device=device, model=model,
                      log=typer.echo)
    typer.echo(f"report: {report}")
