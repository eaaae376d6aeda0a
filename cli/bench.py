"""`rctad bench`: Table X runtime of a checkpoint."""
from __future__ import annotations

from typing import Optional

import typer

from rctad.cli import options
from rctad.config import parse_sets


def register(app: typer.Typer) -> None:
    app.command("bench")(bench)


def bench(
    checkpoint: Optional[str] = options.CHECKPOINT,
    iters: int = typer.Option(20, "--iters", help="Timed frames (after --warmup)."),
    warmup: int = typer.Option(3, "--warmup"),
    dataroot: Optional[str] = options.DATAROOT,
    overrides: Optional[list[str]] = options.SET,
    out: str = typer.Option("runs/bench", "--out"),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace the run already in --out, as a whole."),
    device: str = typer.Option("auto", "--device"),
    precision: str = typer.Option("fp32", "--precision", help="fp32, or amp: autocast in the device's native dtype (bf16 / fp16)."),
) -> None:
    """Parameters, GFLOPs, latency, FPS and peak memory at batch 1 (Table X), into <out>/metrics.json."""
    from rctad.utils.rundir import hold_run_lock

    hold_run_lock(out)   # before torch and the model: a second writer is refused at once
    from rctad.evaluation.bench import run_bench
    from rctad.evaluation.request import check_checkpoint_arg

    sets = {**parse_sets(overrides), **({"data.dataroot": dataroot} if dataroot else {})}
    m = run_bench(check_checkpoint_arg(checkpoint), out, iters=iters, warmup=warmup, device=device, overrides=sets,
                  precision=precision, overwrite=overwrite)["runtime"]
    gflops = "-" if m.get("GFLOPs") is None else f"{m['GFLOPs']:.1f}"
    typer.echo(f"{m['device']} [{m['precision']}]: {m['params_M']:.2f} M params, {gflops} GFLOPs, {m['latency_ms']:.1f} ms, "
               f"{m['fps']:.2f} FPS, peak memory {m['peak_memory_GB']:.2f} GB ({m['memory_kind']})")
