"""The `rctad` command: one typer app; each command lives in its own module of this package.

Commands parse their options, call the library and print. A `UserError` from the library becomes
one line on stderr and exit status 2 (no traceback).
"""
from __future__ import annotations

import functools
import sys

import typer

from rctad.errors import UserError

app = typer.Typer(
    name="rctad",
    help="RCT-AD toolkit: synthesize nuScenes-format data, train, evaluate under corruptions, ablate, report.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root() -> None:
    """RCT-AD toolkit: synthesize nuScenes-format data, train, evaluate under corruptions, ablate, report."""


@functools.cache
def _register() -> None:
    # Each module adds its commands to `app`, once; heavy imports happen inside the commands.
    from rctad.cli import commands
    commands.register(app)


def main() -> None:
    _register()
    try:
        app()
    except UserError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
