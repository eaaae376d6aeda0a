"""`rctad corrupt`: list the corruption types, corrupt one image, or write a contact sheet;
`rctad corrupt export`: a corrupted nuScenes-C-layout copy of a split (cli/corrupt_export.py).

`corrupt` is a command group whose default command is the single-image one: any arguments that do
not start with a sub-command name (`export`) go to it, so `rctad corrupt IMAGE --type T --out O`,
`rctad corrupt --list` and `rctad corrupt --sheet ...` work as before.
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from typer.core import TyperGroup

from rctad.errors import UserError

_DEFAULT = "image"


class _DefaultGroup(TyperGroup):
    """Routes arguments that name no sub-command to the `image` command (hidden)."""

    def parse_args(self, ctx, args):
        if not args or (args[0] not in self.commands and args[0] not in ("--help", "-h")):
            args = [_DEFAULT] + list(args)
        return super().parse_args(ctx, args)


def register(app: typer.Typer) -> None:
    """Add the `corrupt` group (single image by default, `export`) to `app`."""
    from rctad.cli import corrupt_export

    group = typer.Typer(cls=_DefaultGroup, no_args_is_help=False, add_completion=False,
                        help="Corrupt one image: `rctad corrupt IMAGE --type T --severity S --out O` (or --sheet, --list); "
                             "`rctad corrupt export ...`: a corrupted nuScenes-C-layout copy of a split.")
    app.add_typer(group, name="corrupt")
    corrupt_export.register(group)

    @group.command(_DEFAULT, hidden=True)
    def corrupt_command(
        image: Optional[Path] = typer.Argument(None, help="input image (PNG/JPEG), read as BGR"),
        list_types: bool = typer.Option(False, "--list", help="list every type, its family and parameters"),
        type_: Optional[str] = typer.Option(None, "--type", help="corruption type name"),
        severity: int = typer.Option(3, "--severity", help="severity 1..5"),
        seed: int = typer.Option(0, "--seed", help="random seed (non-negative)"),
        out: Optional[Path] = typer.Option(None, "--out", help="output image path (.png, .jpg, ...)"),
        sheet: bool = typer.Option(False, "--sheet", help="write a types x severities contact sheet"),
        types: str = typer.Option("all", "--types", help="sheet rows: types, families, comma list or 'all'"),
        previous: Optional[Path] = typer.Option(None, "--previous", help="previous frame, for 'stuck'"),
    ) -> None:
        """Corrupt IMAGE with --type at --severity, write a --sheet, or --list the types."""
        from rctad import corruptions
        from rctad.corruptions.io import read_image, write_image

        if list_types:
            _print_table(corruptions.parameter_rows())
            return
        if image is None or out is None:
            raise UserError("give IMAGE and --out (and --type NAME, or --sheet), or use --list")
        img = read_image(image)
        prev = read_image(previous) if previous is not None else None
        if sheet:
            result = corruptions.contact_sheet(img, types=types, seed=seed, previous=prev)
        elif type_ is None:
            raise UserError(f"--type is required; valid types: {', '.join(corruptions.TYPES)}")
        else:
            result = corruptions.corrupt(img, type_, severity, seed=seed, previous=prev)
        print(f"wrote {write_image(out, result)}")
        if not sheet and corruptions.REGISTRY[type_].note:   # a record fault: what one image can show of it
            print(corruptions.REGISTRY[type_].note)


def _print_table(rows) -> None:
    from rich.console import Console
    from rich.table import Table

    from rctad.corruptions import SEVERITIES

    table = Table(title="corruption types (parameters for a 704x256 reference image; lengths scale with the diagonal)")
    for col in ("name", "family", "parameter", *map(str, SEVERITIES), "what it does"):
        table.add_column(col, no_wrap=col in ("name", "family"))
    for name, family, unit, params, summary in rows:
        table.add_row(name, family, unit, *params, summary)
    Console().print(table)
