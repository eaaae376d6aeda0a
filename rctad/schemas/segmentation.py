"""segmentation.npz of a predictions folder (docs/interfaces.md §3): `tokens` (S,) strings, `pred`
(S, C, H, W) integer masks of 0 / 1 (already thresholded), `grid` [range_m, H, W] (range NaN when the
writer was not told it, else a positive number of metres)."""
from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from rctad.errors import UserError

FIX = "write it with numpy.savez(tokens=(S,), pred=(S, C, H, W) uint8 of 0/1, grid=[range_m, H, W])"


def read_archive(path: Path) -> tuple[list[str], np.ndarray, np.ndarray]:
    """tokens (S,), pred (S, C, H, W) of 0 / 1, grid (3,); anything else refused in one line."""
    try:
        with np.load(path, allow_pickle=False) as z:
            tokens, pred, grid = z["tokens"], z["pred"], z["grid"]
    except (OSError, ValueError, KeyError, EOFError, AttributeError, zipfile.BadZipFile) as err:
        raise UserError(f"{path} is not a segmentation archive ({type(err).__name__}: {err}); {FIX}") from None
    check_arrays(path, tokens, pred, grid)
    return [str(t) for t in tokens], pred, grid


def check_arrays(path: Path, tokens: np.ndarray, pred: np.ndarray, grid: np.ndarray) -> None:
    """Shapes, dtypes and values of the three arrays (module docstring)."""
    if tokens.ndim != 1 or tokens.dtype.kind not in "US" or pred.ndim != 4 or len(tokens) != len(pred) \
            or grid.shape != (3,) or grid.dtype.kind not in "fiu":
        raise UserError(f"{path}: tokens {tokens.shape} {tokens.dtype}, pred {pred.shape}, grid {grid.shape} "
                        f"{grid.dtype} do not fit; {FIX}")
    if pred.dtype.kind not in "biu" or (pred.size and (pred.max() > 1 or pred.min() < 0)):
        raise UserError(f"{path}: pred must be thresholded masks of 0 / 1 (found dtype {pred.dtype}); {FIX}")
    g = grid.astype(np.float64)
    if not np.isfinite(g[1:]).all() or g[1] != pred.shape[2] or g[2] != pred.shape[3]:
        raise UserError(f"{path}: grid {g.tolist()} does not match masks of {pred.shape[2:]}; {FIX}")
    if not (np.isnan(g[0]) or (np.isfinite(g[0]) and g[0] > 0)):
        raise UserError(f"{path}: grid range {g[0]} must be a positive number of metres (NaN: unknown); {FIX}")
