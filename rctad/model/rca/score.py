"""Reliability score R_t (Eq. 2) and the blend weight lambda of the meta-update (Eq. 4).

Both accept Python floats or torch tensors (broadcast element-wise) and return the same kind.
"""
from __future__ import annotations

import math
from typing import Sequence

import torch

_CUE_NAMES = ("iou", "conf", "entropy", "stability", "clarity")
_TOL = 1e-6


def _check_alphas(alphas: Sequence[float]) -> tuple[float, ...]:
    alphas = tuple(float(a) for a in alphas)
    if len(alphas) != 5:
        raise ValueError(f"alphas must be five weights, got {len(alphas)}")
    if any(a < 0 for a in alphas) or abs(sum(alphas) - 1.0) > _TOL:
        raise ValueError(f"alphas must be non-negative and sum to 1, got {alphas} (sum {sum(alphas):.6f})")
    return alphas


def _check_cue(name: str, value) -> None:
    if isinstance(value, torch.Tensor):
        if value.numel() == 0:
            return
        lo, hi = float(value.detach().min()), float(value.detach().max())
    else:
        lo = hi = float(value)
    if math.isnan(lo) or math.isnan(hi) or lo < -_TOL or hi > 1.0 + _TOL:
        raise ValueError(f"reliability cue '{name}' must lie in [0, 1], got range [{lo:.4f}, {hi:.4f}]")


def reliability_score(iou, conf, entropy, stability, clarity, alphas: Sequence[float]):
    """Eq. 2: R_t = a1 IoU_t + a2 Conf_t + a3 (1 - H_t) + a4 S_t + a5 P_t.

    `entropy` is H_t itself (this function applies 1 - H_t). Every cue must lie in [0, 1] and the
    alphas must sum to 1, so R_t lies in [0, 1]; otherwise ValueError.
    A cue passed as None is *unavailable* (e.g. IoU_t on the first frame of a scene, or the
    detection cues when the Detection and Segmentation Head is switched off): it is left out and the
    remaining alphas are renormalised to sum to 1. All five None is a ValueError.
    """
    alphas = _check_alphas(alphas)
    cues = (iou, conf, entropy, stability, clarity)
    present = [(name, a, c) for name, a, c in zip(_CUE_NAMES, alphas, cues) if c is not None]
    if not present:
        raise ValueError("reliability_score needs at least one cue, all five are None")
    weight = sum(a for _, a, _ in present)
    if weight <= 0:
        raise ValueError(f"the available cues {[n for n, _, _ in present]} all have alpha 0")
    total = 0.0
    for name, a, c in present:
        _check_cue(name, c)
        term = (1.0 - c) if name == "entropy" else c
        total = total + (a / weight) * term
    if isinstance(total, torch.Tensor):
        return total.clamp(0.0, 1.0)
    return min(max(float(total), 0.0), 1.0)


def blend_weight(r_current, r_memory, eps: float = 1e-8):
    """lambda^(k) of Eq. 4: R_t^(k-1) / (R_t^(k-1) + R_m*), the share kept of the current estimate.

    Both zero gives 0.5 (no evidence either way); floats in, float out; tensors broadcast.
    """
    if isinstance(r_current, torch.Tensor) or isinstance(r_memory, torch.Tensor):
        rc = torch.as_tensor(r_current, dtype=torch.float32)
        rm = torch.as_tensor(r_memory, dtype=torch.float32)
        denom = rc + rm
        return torch.where(denom > eps, rc / denom.clamp_min(eps), torch.full_like(denom, 0.5))
    rc, rm = float(r_current), float(r_memory)
    if rc < 0 or rm < 0:
        raise ValueError(f"reliabilities must be non-negative, got {rc}, {rm}")
    return 0.5 if rc + rm <= eps else rc / (rc + rm)
