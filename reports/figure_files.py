"""A report figure as a file: the `Figure` entry (title, PNG path, caption), `save` (atomic PNG) and
`slug` (a label made safe for a file name). Shared by every figure module and the training section,
so that none of them imports `figures` (which imports them)."""
from __future__ import annotations

from pathlib import Path

from rctad.utils.io import atomic_path

Figure = tuple[str, Path, str]  # (title, png path, caption)


def save(fig, path: Path) -> Path:
    """Save a figure atomically (temp file in the same folder, then rename) and close it."""
    import matplotlib.pyplot as plt   # the caller made `fig`, so matplotlib is loaded (Agg) already

    try:
        with atomic_path(path, ".png") as tmp:
            fig.savefig(tmp, dpi=110, bbox_inches="tight")
    finally:
        plt.close(fig)
    return path


def slug(text: str) -> str:
    """A file-name-safe version of a label."""
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in text)[:60]
