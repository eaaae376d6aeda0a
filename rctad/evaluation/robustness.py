"""Robustness metrics over a corruption grid: RR / mRR, CE / mCE, and AUROC of 1 - R_t.

Protocol (../shared/notes/metrics.md, "Robustness"; anchors RoboBEV / nuScenes-C and ImageNet-C):

* A grid holds, per corruption c and severity s, one metric value m_{c,s}; per corruption the
  severities are pooled by their mean, m_c = mean_s m_{c,s} (RoboBEV pools the same way; for CE it
  equals ImageNet-C's ratio of sums over severities when model and baseline share the severities).
* Higher-is-better metrics (NDS, mAP, AMOTA, mIoU, in [0, 1]):
    RR_c = m_c / m_clean;   CE_c = (1 - m_c) / (1 - b_c)   (b = the named baseline model).
* Lower-is-better metrics (L2 in metres, collision rate in percent): the metric *is* the error, so
    RR_c = m_clean / m_c    (1 = unaffected, < 1 = degraded, the same reading as for NDS);
    CE_c = m_c / b_c         (ImageNet-C's error ratio; < 1 = fewer errors than the baseline).
  A zero denominator gives None (e.g. a collision rate of 0 % clean and corrupted).
* mRR, mCE: means over the corruptions that have a value.
* AUROC of s_t = 1 - R_t against the schedule's ground truth (frame corrupted or not), per corruption:
  the rank-based (Mann-Whitney) estimate, P(s_pos > s_neg) + 0.5 P(s_pos = s_neg), with mid-ranks for
  ties; None when only one class is present.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
from scipy.stats import rankdata

HIGHER_IS_BETTER = {"NDS": True, "mAP": True, "AMOTA": True, "mIoU": True, "EPA": True,
                    "L2": False, "collision": False, "minADE": False, "minFDE": False,
                    "PDMS": True, "NC": True}   # pdm-open (NAVSIM's PDM score and its no-collision term)
PROTOCOL = ("RR = m/m_clean (higher-better) or m_clean/m (lower-better); CE = (1-m)/(1-m_base) "
            "(higher-better) or m/m_base (lower-better); severities pooled by mean")


def _div(a: float | None, b: float | None) -> float | None:
    if a is None or b is None or not np.isfinite(a) or not np.isfinite(b) or b == 0:
        return None
    return float(a / b)


def resilience_rate(corrupt: float, clean: float, higher_is_better: bool) -> float | None:
    """RR of one corruption (module doc)."""
    return _div(corrupt, clean) if higher_is_better else _div(clean, corrupt)


def corruption_error(corrupt: float, baseline_corrupt: float, higher_is_better: bool) -> float | None:
    """CE of one corruption against the baseline model under the same corruption (module doc)."""
    if higher_is_better:
        if corrupt is None or baseline_corrupt is None:
            return None
        return _div(1.0 - corrupt, 1.0 - baseline_corrupt)
    return _div(corrupt, baseline_corrupt)


def pool_severities(values: Mapping[int | str, float | None]) -> float | None:
    """{severity: metric} -> their mean (None when none has a value)."""
    v = [float(x) for x in values.values() if x is not None and np.isfinite(x)]
    return float(np.mean(v)) if v else None


def auroc(scores: Sequence[float], labels: Sequence[bool]) -> float | None:
    """Rank-based AUROC of `scores` for positive `labels` (ties get half credit); None with one class."""
    scores = np.asarray(scores, dtype=np.float64)
    labels = np.asarray(labels, dtype=bool)
    n_pos, n_neg = int(labels.sum()), int((~labels).sum())
    if n_pos == 0 or n_neg == 0:
        return None
    ranks = rankdata(scores)  # mid-ranks for ties
    u = ranks[labels].sum() - n_pos * (n_pos + 1) / 2
    return float(u / (n_pos * n_neg))


def reliability_auroc(reliability: Sequence[float], corrupted: Sequence[bool]) -> float | None:
    """AUROC of 1 - R_t as a detector of the frames the schedule corrupted."""
    return auroc(1.0 - np.asarray(reliability, dtype=np.float64), corrupted)


@dataclass
class MetricRobustness:
    metric: str
    higher_is_better: bool
    clean: float | None
    baseline: str | None
    per_corruption: dict[str, dict] = field(default_factory=dict)  # c -> {"value", "RR", "CE"}
    mRR: float | None = None
    mCE: float | None = None

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def metric_robustness(metric: str, clean: float | None, grid: Mapping[str, Mapping[int | str, float | None]],
                      baseline_grid: Mapping[str, Mapping[int | str, float | None]] | None = None,
                      baseline: str | None = None, higher_is_better: bool | None = None) -> MetricRobustness:
    """RR / CE per corruption and their means for one metric.

    `grid[c][s]` is the model's metric under corruption c at severity s; `baseline_grid` the same for
    the named baseline run (CE is None where it is missing).
    """
    hib = HIGHER_IS_BETTER[metric] if higher_is_better is None else higher_is_better
    out = MetricRobustness(metric, hib, clean, baseline)
    for c, by_sev in grid.items():
        m = pool_severities(by_sev)
        b = pool_severities(baseline_grid[c]) if baseline_grid and c in baseline_grid else None
        out.per_corruption[c] = {"value": m, "RR": resilience_rate(m, clean, hib) if m is not None else None,
                                 "CE": corruption_error(m, b, hib) if m is not None else None}
    rr = [v["RR"] for v in out.per_corruption.values() if v["RR"] is not None]
    ce = [v["CE"] for v in out.per_corruption.values() if v["CE"] is not None]
    out.mRR = float(np.mean(rr)) if rr else None
    out.mCE = float(np.mean(ce)) if ce else None
    return out


def robustness_summary(metrics: Mapping[str, tuple[float | None, Mapping, Mapping | None]],
                       baseline: str | None, aurocs: Mapping[str, float | None] | None = None) -> dict:
    """{metric: (clean, grid, baseline_grid)} and per-corruption AUROCs -> robustness.json content."""
    return {"protocol": PROTOCOL, "baseline": baseline,
            "metrics": {k: metric_robustness(k, clean, g, bg, baseline).to_dict()
                        for k, (clean, g, bg) in metrics.items()},
            "auroc": dict(aurocs or {})}
