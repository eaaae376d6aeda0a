"""`rctad ablate`: the paper's ablations (Tables VI-IX) on one checkpoint, or retrained."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rctad.cli import options
from rctad.config import parse_sets


def register(app: typer.Typer) -> None:
    app.command("ablate")(ablate)


def ablate(
    checkpoint: Optional[str] = options.CHECKPOINT,
    no_filo: bool = typer.Option(False, "--no-filo", help="Table VII: FILO short-term buffer off."),
    no_rca: bool = typer.Option(False, "--no-rca", help="Table VII: RCA off."),
    tau: Optional[str] = typer.Option(None, "--tau", help="Table VIII: thresholds, e.g. 0.65,0.75,0.85."),
    alpha_sweep: bool = typer.Option(False, "--alpha-sweep", help="Table IX: alpha_1, alpha_2 moved by +-0.10, the rest rescaled."),
    components: bool = typer.Option(False, "--components", help="Table VI: RCA / planner / Det&Seg head rows."),
    retrain: bool = typer.Option(False, "--retrain", help="Train each learned variant (Table VI) instead of switching at inference."),
    dataroot: Optional[str] = options.DATAROOT,
    version: Optional[str] = options.VERSION,
    split: Optional[str] = typer.Option(None, "--split"),
    corrupt: Optional[str] = typer.Option(None, "--corrupt", help="Evaluate every variant under this corruption type."),
    severity: str = typer.Option("3", "--severity", help="The one level 1..5 of --corrupt (default 3), read as `rctad eval --severity` reads a level."),
    frames: str = typer.Option("all", "--frames"),
    cameras: str = typer.Option("all", "--cameras"),
    overrides: Optional[list[str]] = options.SET,
    seed: int = typer.Option(0, "--seed"),
    out: Optional[str] = typer.Option(None, "--out", help="Ablation directory to write (default: the first free runs/ablate[-CORRUPT][-N])."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing run at --out as a whole (without it, an existing run is refused)."),
    device: str = typer.Option("auto", "--device"),
) -> None:
    """Each variant becomes a run directory under --out; ablation.json summarises them."""
    from rctad.utils.run_names import default_out
    from rctad.utils.rundir import hold_run_lock

    out = out or str(default_out("ablate", corrupt))
    hold_run_lock(out)   # before torch and the model: a second writer is refused at once
    from rctad.ablation.request import around_checkpoint_alphas, build_variants, corruption_for, train_variant
    variants = build_variants(no_filo=no_filo, no_rca=no_rca, tau=tau, alpha_sweep=alpha_sweep, components=components)
    schedule = corruption_for(corrupt, severity, frames, cameras, seed)   # before torch: a typo is refused at once
    from rctad.ablation.run import format_summary, run_ablation
    from rctad.evaluation.request import EvalRequest, check_checkpoint_arg
    base = EvalRequest(checkpoint=check_checkpoint_arg(checkpoint), out=Path(out), overwrite=overwrite, dataroot=dataroot, version=version,
                       split=split, overrides=parse_sets(overrides), seed=seed, device=device, corruption=schedule)
    variants = around_checkpoint_alphas(variants, base.checkpoint)
    summary = run_ablation(base, variants, retrain=retrain, train_fn=train_variant(str(base.checkpoint), device),
                           on_variant=lambda v: typer.echo(f"variant {v.name}: {v.description}"))
    typer.echo(format_summary(summary))
    typer.echo(f"ablation directory: {out}")
