"""The Eq. 2 weights alpha_1..alpha_5 fitted on training frames (the paper calibrates them on the nuScenes
validation set, Section III-B; we never look at val).

Inputs are the calibrated cues (rctad/model/rca/cues.py `calibrate_cues`) of clean training frames and of
the same frames under the calibration faults (rctad/train/calibrate.py: noise and occlusion, families
that `rctad demo`'s grid does not contain). Every weight vector on the simplex in steps of `step` is
scored; the chosen one
  1. keeps at least `clean_share` of the clean frames reliable (R_t >= tau), and among those
  2. routes the largest share of the corrupted frames to repair or fallback (R_t < tau), then
  3. ranks corrupted below clean best (AUROC of 1 - R_t), then
  4. lies nearest (L1) to the configured weights (the paper's, when the frames cannot tell).
Where no weight vector keeps `clean_share` of the clean frames reliable, the configured weights stay.
Pure numpy on small arrays: 10626 candidates at step 0.05, a few hundred frames.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass

import numpy as np

CUE_ORDER = ("iou", "conf", "entropy", "stability", "clarity")   # rctad.model.rca.module.CUE_KEYS


@dataclass(frozen=True)
class AlphaFit:
    alphas: tuple[float, ...]          # the weights chosen (the configured ones when `fitted` is False)
    fitted: bool
    clean_reliable: float              # share of clean frames with R_t >= tau under `alphas`
    corrupted_routed: float            # share of corrupted frames with R_t < tau
    auroc: float                       # of 1 - R_t, corrupted (positive) against clean
    frames: tuple[int, int]            # (clean, corrupted) frames the fit saw

    def to_dict(self) -> dict:
        return asdict(self)


def simplex_grid(step: float, k: int = 5) -> np.ndarray:
    """(M, k) every weight vector with entries in multiples of `step` summing to 1."""
    n = round(1.0 / step)
    rows = [c for c in itertools.product(range(n + 1), repeat=k - 1) if sum(c) <= n]
    return np.array([[*c, n - sum(c)] for c in rows], dtype=np.float64) / n


def goodness_matrix(rows: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """Cue dicts -> (goodness (F, 5): the cue, 1 - H for the entropy; present (F, 5) 0 / 1)."""
    good = np.zeros((len(rows), len(CUE_ORDER)))
    present = np.zeros_like(good)
    for i, row in enumerate(rows):
        for j, key in enumerate(CUE_ORDER):
            v = row.get(key)
            if v is None or not math.isfinite(float(v)):
                continue
            good[i, j] = 1.0 - float(v) if key == "entropy" else float(v)
            present[i, j] = 1.0
    return good, present


def reliability_all(good: np.ndarray, present: np.ndarray, alphas: np.ndarray) -> np.ndarray:
    """Eq. 2 for every frame and weight vector: (F, 5), (F, 5), (M, 5) -> (F, M); the alphas of missing cues
    renormalised away as `reliability_score` does (a frame with no weighted cue scores 1)."""
    num = (good * present) @ alphas.T
    den = present @ alphas.T
    return np.where(den > 1e-12, num / np.maximum(den, 1e-12), 1.0).clip(0.0, 1.0)


def auroc(pos: np.ndarray, neg: np.ndarray) -> np.ndarray:
    """AUROC of scores (P, M) against (N, M), per column; ties count one half (Mann-Whitney)."""
    total = np.zeros(pos.shape[1])
    for row in pos:                                                          # (M,) against (N, M)
        total += (row[None, :] > neg).mean(axis=0) + 0.5 * (row[None, :] == neg).mean(axis=0)
    return total / max(1, pos.shape[0])


def fit_alphas(clean: list[dict], corrupted: list[dict], tau: float, configured: tuple[float, ...],
               *, clean_share: float = 0.975, step: float = 0.05) -> AlphaFit:
    """Choose the Eq. 2 weights by the rules of the module docstring."""
    grid = simplex_grid(step)
    r_clean = reliability_all(*goodness_matrix(clean), grid)                 # (Fc, M)
    r_bad = reliability_all(*goodness_matrix(corrupted), grid)               # (Fb, M)
    keep = (r_clean >= tau).mean(axis=0)
    routed = (r_bad < tau).mean(axis=0)
    auc = auroc(1.0 - r_bad, 1.0 - r_clean)
    distance = np.abs(grid - np.asarray(configured)[None, :]).sum(axis=1)
    ok = keep >= clean_share
    frames = (len(clean), len(corrupted))
    if not ok.any() or not clean or not corrupted:
        own = np.asarray(configured, dtype=np.float64)[None, :]
        rc, rb = reliability_all(*goodness_matrix(clean), own), reliability_all(*goodness_matrix(corrupted), own)
        return AlphaFit(tuple(configured), False, float((rc >= tau).mean()) if clean else math.nan,
                        float((rb < tau).mean()) if corrupted else math.nan,
                        float(auroc(1 - rb, 1 - rc)[0]) if clean and corrupted else math.nan, frames)
    order = np.lexsort((distance, -auc, -routed, ~ok))                       # last key sorts first
    best = int(order[0])
    alphas = tuple(round(float(a), 4) for a in grid[best])
    return AlphaFit(alphas, True, float(keep[best]), float(routed[best]), float(auc[best]), frames)
