"""DataFrame -> markdown pipe table: None/NaN print as "-", numbers with the table's formats."""
from __future__ import annotations

import math
from typing import Any

import pandas as pd

MISSING = "-"


def cell(value: Any, fmt: str | None) -> str:
    """One cell as text: "-" for None/NaN, booleans as ticks, numbers with `fmt`."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return MISSING
    if isinstance(value, bool):
        return "✓" if value else "×"
    if isinstance(value, (int, float)) and fmt:
        return format(value, fmt)
    return str(value).replace("|", "\\|").replace("\n", " ")


def markdown_table(df: pd.DataFrame, formats: dict[str, str] | None = None) -> str:
    """A pipe table; numeric columns are right-aligned."""
    formats = formats if formats is not None else df.attrs.get("formats", {})
    cols = [str(c) for c in df.columns]
    numeric = [bool(formats.get(c)) for c in cols]
    lines = ["| " + " | ".join(cols) + " |",
             "|" + "|".join("---:" if n else "---" for n in numeric) + "|"]
    for _, row in df.iterrows():
        lines.append("| " + " | ".join(cell(row[c], formats.get(c)) for c in df.columns) + " |")
    return "\n".join(lines)
