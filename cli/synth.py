"""`rctad synth`: write a synthetic nuScenes-format dataset that the nuscenes-devkit reads."""
from __future__ import annotations

import typer

from rctad.errors import UserError


def register(app: typer.Typer) -> None:
    app.command("synth")(synth)


def _parse_hw(text: str) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise UserError(f"--image-size must look like 900x1600 (H x W), got '{text}'") from None
    return h, w


def _check(folder: str) -> None:
    from rctad.synth.digests import check_report

    status, lines = check_report(folder)
    for line in lines:
        typer.echo(line)
    raise typer.Exit(status)


def synth(
    out: str = typer.Option(None, "--out", help="Dataroot to create (must not exist or be empty, unless --overwrite)."),
    scenes: int = typer.Option(10, "--scenes", help="Number of scenes (10 with a *-mini version: the real mini scene names)."),
    samples_per_scene: int = typer.Option(40, "--samples-per-scene", help="Key frames per scene (2 Hz)."),
    image_size: str = typer.Option("900x1600", "--image-size", help="Camera image size HxW."),
    seed: int = typer.Option(0, "--seed", help="Same seed, same bytes."),
    version: str = typer.Option("v1.0-mini", "--version", help="Table folder name (devkit version)."),
    workers: int = typer.Option(2, "--workers", help="Rendering processes."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing dataroot (atomically)."),
    other_categories: bool = typer.Option(True, "--other-categories/--no-other-categories",
                                          help="Objects of the categories outside the 10 detection classes "
                                               "(off: the set as written before they were added)."),
    check: str = typer.Option(None, "--check", help="Compare the set written in this folder, file by file, with the "
                                                    "reference digests recorded for its parameters (exit 1: differs)."),
) -> None:
    """Write the synthetic world (13 tables, six cameras, LIDAR_TOP, map expansion) to --out."""
    from rctad.synth import read_summary, write_dataset

    if check is not None:
        if out is not None:
            raise UserError("give either --out (write a set) or --check (compare a written set), not both")
        _check(check)
    if out is None:
        raise UserError("give --out DIR to write a set, or --check DIR to compare a written set with its reference")
    root = write_dataset(out, scenes=scenes, samples_per_scene=samples_per_scene, image_hw=_parse_hw(image_size),
                         seed=seed, version=version, workers=workers, overwrite=overwrite,
                         other_categories=other_categories)
    s = read_summary(root)
    typer.echo(f"wrote {root} ({s['version']}): {s['scenes']} scenes, {s['samples']} samples, "
               f"{s['image_hw'][0]}x{s['image_hw'][1]} images, {s['seconds']:.1f} s")
    typer.echo("boxes per class: " + ", ".join(f"{k} {v}" for k, v in s["boxes_per_class"].items()))
    if s.get("boxes_other_categories"):
        typer.echo("boxes of other categories: " + ", ".join(f"{k} {v}" for k, v in s["boxes_other_categories"].items()))
    typer.echo("commands: " + ", ".join(f"{k} {v}" for k, v in s["commands"].items()))
    typer.echo("splits: " + ", ".join(f"{k} ({len(v)} scenes)" for k, v in s["splits"].items())
               + (" (devkit mini_train / mini_val apply too)" if s["scenes"] == 10 and s["version"].endswith("mini") else ""))
