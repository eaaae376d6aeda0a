"""`rctad report RUNS... --out report.md [--no-paper]`: parse, call rctad.reports, print the path."""
from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    """Add the `report` command to `app`."""

    @app.command("report")
    def report(
        runs: list[Path] = typer.Argument(..., help="Run directories, corruption grids or ablation directories."),
        out: Path = typer.Option(Path("report.md"), "--out", "-o", help="Markdown file to write; figures go in <stem>_figures/."),
        paper: bool = typer.Option(True, "--paper/--no-paper", help="Show the paper's reported rows beside the measured ones."),
    ) -> None:
        """Tables I-X, robustness tables and figures from run directories, as one markdown report."""
        from rctad.reports.markdown import write_report

        path = write_report(runs, out, include_paper=paper)
        typer.echo(str(path))
