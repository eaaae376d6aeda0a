"""`rctad eval` (one condition or a corruption grid) and `rctad score` (saved predictions only)."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rctad.cli import options
from rctad.config import parse_sets

PROTOCOL_OPTION = typer.Option("vad", "--protocol", help="Reference protocol(s) to score side by side: vad (Table I, default), uniad, sparsedrive, pdm-open (NAVSIM's PDM score: NC, DAC, TTC, EP, C, PDMS), rctad, comma-separated, or all (docs/protocols.md).")


SUBSET_OPTION = typer.Option(None, "--subset", help="Also score planning on a frame subset: hard (constant velocity's 3 s error > 4.5 m, any dataroot) or event:NAME (the synthetic set's event table: yield, stop-for-lead, obstacle, pass, cut-in, pull-out, follow, turn, free); docs/protocols.md.")


def register(app: typer.Typer) -> None:
    app.command("eval")(eval_command)
    app.command("score")(score_command)


def eval_command(
    checkpoint: Optional[str] = options.CHECKPOINT,
    dataroot: Optional[str] = options.DATAROOT,
    version: Optional[str] = options.VERSION,
    split: Optional[str] = typer.Option(None, "--split", help="Split to evaluate (default: the config's val split)."),
    corrupt: Optional[str] = typer.Option(None, "--corrupt", help="Corruption type, family or 'all' (see `rctad corrupt --list`), or a list of them; TYPE:S runs that type at severity S only. RoboBEV's nuScenes-C types (CameraCrash, FrameLost, MotionBlur, ColorQuant, Brightness, LowLight, Fog, Snow; 'nuscenes-c' for all 8) run as `rctad corrupt export` makes them (docs/nuscenes-c.md)."),
    severity: Optional[str] = typer.Option(None, "--severity", help="Our types: 1..5, a list like 1,3,5, or 'all' (default 3). nuScenes-C types: easy | mid | hard, a list, or 'all' (default mid)."),
    cameras: str = typer.Option("all", "--cameras", help="all | CAM_FRONT,CAM_BACK | k:N (N cameras at random)."),
    frames: str = typer.Option("all", "--frames", help="all | a fraction like 0.3 | bursts:L:M (L frames every M)."),
    baseline: Optional[str] = typer.Option(None, "--baseline", help="Grid directory of a baseline model, for CE / mCE."),
    overrides: Optional[list[str]] = options.SET,
    seed: int = typer.Option(0, "--seed", help="Seed of the corruption schedule."),
    subset: Optional[str] = SUBSET_OPTION,
    planning_protocol: str = typer.Option("vad", "--planning-protocol", help="Reduction of the ego-frame 'planning' block: vad (averaged over steps 1..2t, default) or uniad (at step 2t); both are always stored."),
    protocol: str = PROTOCOL_OPTION,
    planning_probe: bool = typer.Option(False, "--planning-probe", help="Plan the frames again with every camera black and without ego status; metrics.json gains a perception_dependence block (L2, NC, DAC, PDMS and plan displacement; docs/protocols.md)."),
    out: Optional[str] = typer.Option(None, "--out", help="Run directory to write (default: the first free runs/eval[-CORRUPT][-N])."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing run at --out as a whole (without it, an existing run is refused)."),
    device: str = typer.Option("auto", "--device"),
    images_from: Optional[str] = typer.Option(None, "--images-from", help="Read camera images from a nuScenes-C "
                                              "level folder (e.g. nuScenes-C/Fog/mid), or a root of them for a grid."),
) -> None:
    """Every metric of Tables I-V into a run directory; with --corrupt, a grid with RR / CE / AUROC."""
    from rctad.evaluation.grid_spec import grid_spec
    from rctad.evaluation.protocols import parse_protocols
    from rctad.evaluation.request import EvalRequest, check_checkpoint_arg, check_probe_arg
    from rctad.utils.run_names import default_out
    from rctad.utils.rundir import hold_run_lock

    # every argument is checked before torch and the model load (a refusal is instant)
    check_probe_arg(planning_probe, corrupt, images_from)
    spec = None if corrupt is None or images_from is not None else grid_spec(corrupt, severity, frames=frames,
                                                                               cameras=cameras, baseline=baseline)
    from rctad.evaluation.subsets import check_subset_name
    subset = check_subset_name(subset)
    out = out or str(default_out("eval", corrupt))
    hold_run_lock(out)   # before torch and the model: a second writer is refused at once
    req = EvalRequest(subset=subset, checkpoint=check_checkpoint_arg(checkpoint), out=Path(out), overwrite=overwrite, dataroot=dataroot, version=version,
                      split=split, overrides=parse_sets(overrides), seed=seed, device=device,
                      planning_protocol=planning_protocol, protocols=parse_protocols(protocol),
                      planning_probe=planning_probe)
    from rctad.evaluation.grid import evaluate_grid
    from rctad.evaluation.nuscenes_c import format_published
    from rctad.evaluation.runner import evaluate
    from rctad.evaluation.summary import format_metrics, format_robustness

    if images_from is not None:
        _eval_images_from(req, images_from, corrupt, baseline, out)
        return
    if spec is None:
        typer.echo(format_metrics(evaluate(req)))
        typer.echo(f"run directory: {out}")
        return
    robustness = evaluate_grid(req, spec, on_condition=lambda tag: typer.echo(f"evaluating {tag} ..."))
    typer.echo(format_robustness(robustness))
    if "published_baseline" in robustness:
        typer.echo(format_published(robustness["published_baseline"]))
    typer.echo(f"grid directory: {out}")


def _eval_images_from(req, images_from: str, corrupt: Optional[str], baseline: Optional[str], out: str) -> None:
    from rctad.errors import UserError
    from rctad.evaluation.nuscenes_c import evaluate_images_from, format_published
    from rctad.evaluation.summary import format_metrics, format_robustness

    if corrupt is not None:
        raise UserError("--images-from reads images that are already corrupted; drop --corrupt")
    result = evaluate_images_from(req, images_from, baseline, on_condition=lambda tag: typer.echo(f"evaluating {tag} ..."))
    if "published_baseline" in result:
        typer.echo(format_robustness(result))
        typer.echo(format_published(result["published_baseline"]))
    else:
        typer.echo(format_metrics(result))
    typer.echo(f"run directory: {out}")


def score_command(
    predictions: str = typer.Argument(..., help="A run's predictions/ folder (or the run directory)."),
    dataroot: Optional[str] = options.DATAROOT,
    version: str = typer.Option("v1.0-mini", "--version"),
    split: str = typer.Option("mini_val", "--split"),
    out: Optional[str] = typer.Option(None, "--out", help="Write metrics.json here (default: print only)."),
    protocol: str = PROTOCOL_OPTION,
    allow_missing: bool = typer.Option(False, "--allow-missing", help="Score files that lack some samples of the split (the count is reported) instead of refusing them."),
    subset: Optional[str] = SUBSET_OPTION,
) -> None:
    """Recompute every metric from saved predictions (a folder may hold only some tasks), without the model."""
    from rctad.evaluation.protocols import parse_protocols
    from rctad.evaluation.subsets import check_subset_name
    from rctad.evaluation.summary import format_metrics, score_saved

    subset = check_subset_name(subset)
    typer.echo(format_metrics(score_saved(predictions, dataroot, version, split, out,
                                          protocols=parse_protocols(protocol), allow_missing=allow_missing,
                                          subset=subset)))
