"""`rctad report RUNS... --out report.md [--no-paper]`: parse, call rctad.reports, print the path."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer


def register(app: typer.Typer) -> None:
    """Add the `report` command to `app`."""

    @app.command("report")
    def report(
        runs: Optional[list[Path]] = typer.Argument(None, help="Run directories, corruption grids or ablation directories (default: every one under runs/, newest first)."),
        out: Path = typer.Option(Path("report.md"), "--out", "-o", help="Markdown file to write; figures go in <stem>_figures/."),
        paper: bool = typer.Option(True, "--paper/--no-paper", help="Show the paper's reported rows beside the measured ones."),
    ) -> None:
        """Tables I-X, robustness tables and figures from run directories, as one markdown report."""
        from rctad.reports.markdown import write_report
        from rctad.reports.runs import default_report_runs

        path = write_report(list(runs) if runs else default_report_runs(), out, include_paper=paper)
        typer.echo(str(path))
