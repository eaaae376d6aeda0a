"""`rctad models`: the shipped models (rctad/zoo.py), and a check of their installed weights."""
from __future__ import annotations

from typing import Optional

import typer


def register(app: typer.Typer) -> None:
    app.command("models")(models)


def models(
    verify: Optional[str] = typer.Option(None, "--verify", help="Check a shipped model: sha256, then its probe frames against the card."),
) -> None:
    """List the models shipped with the package (use a name as `--checkpoint NAME`)."""
    from rctad.shipping import verify_shipped
    from rctad.zoo import describe_shipped

    if verify is not None:
        typer.echo(verify_shipped(verify))
        return
    typer.echo(describe_shipped())
