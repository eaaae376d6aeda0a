"""SparseDrive's motion metrics (minADE, minFDE, MR, EPA for car and pedestrian), after swc-17/SparseDrive
`projects/mmdet3d_plugin/datasets/evaluation/motion/motion_utils.py` (`motion_name_mapping`, `load_gt`,
`accumulate`, `prediction_metrics`, `traj_fde`) and `motion_eval_uniad.py` (`MotionEval.evaluate`), which
reuse the nuScenes devkit's `filter_eval_boxes`, `cummean` and `calc_tp` (called here, not re-written).

Rules, each as the reference applies it:
* Names are mapped before anything else: car, truck, construction_vehicle, bus, trailer, motorcycle and
  bicycle -> "car"; pedestrian -> "pedestrian"; barrier, traffic_cone -> "barrier". The devkit's
  class_range then applies to the mapped name, so two-wheelers keep up to 50 m (not 40 m), and its
  bike-rack rule (only for the names bicycle / motorcycle) no longer applies. GT boxes need lidar + radar
  points > 0 (`filter_eval_boxes`); predictions below score 0.2 are not written (our motion.jsonl rule).
* GT future: the instance's following annotations, up to 12 (6 s at 2 Hz; `get_future_for_agent`);
  positions only, so any rigid frame gives the same errors: we score in the ego frame.
* Matching (`accumulate`): predictions of a class over the whole split, descending by score (ties: the
  later prediction first, the devkit's `sorted(...)[::-1]`); each takes the nearest untaken GT of its
  sample by centre distance; a match needs < 2 m. A matched GT with no future scores zero minADE,
  minFDE and miss (`prediction_metrics` returns 0, 0, 0).
* minADE / minFDE / MR: the running mean of the matched errors (`cummean`) resampled on the 101-point
  recall axis through the confidences, then `calc_tp` with min_recall 0.1: the mean from recall 0.11 to
  the highest recall reached (1.0 where that is below 0.11, the devkit's convention).
* EPA (`EPA_`, the reported one): a second pass in the same order; a hit needs centre distance < 2 m to the
  nearest untaken GT and a min-over-modes error < 2 m at that GT's last future step (at most 12; a GT
  without a future never hits); EPA = (hits - 0.5 * false positives of the first pass) / all GT of the
  class, with or without a future.
* Where the reference raises (a class without GT, or no match at all) the group's values are None.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Mapping, Sequence

import numpy as np

from rctad.data.records import SampleRecord
from rctad.evaluation.motion import AgentPrediction, class_name

REFERENCE = "SparseDrive motion_utils.py: accumulate / prediction_metrics / traj_fde + devkit calc_tp (min_recall 0.1)"
LABEL = "SparseDrive motion (names mapped before range filter; recall-interpolated TP errors; EPA over all GT)"
NAME_MAP = {"car": "car", "truck": "car", "construction_vehicle": "car", "bus": "car", "trailer": "car",
            "motorcycle": "car", "bicycle": "car", "pedestrian": "pedestrian", "traffic_cone": "barrier",
            "barrier": "barrier"}
CLASS_RANGE = {"car": 50.0, "pedestrian": 40.0, "barrier": 30.0}  # detection_cvpr_2019, by mapped name
GROUPS = ("car", "pedestrian")
DIST_TH, MISS_TH, SCORE_TH, MIN_RECALL, NELEM, FINAL_STEP = 2.0, 2.0, 0.2, 0.1, 101, 12


@dataclass
class _Box:
    sample: int
    center: np.ndarray          # (2,)
    traj: np.ndarray            # GT: (S, 2) S <= 12 future positions; prediction: (K, T, 2)
    score: float = -1.0


def _in_range(center, name: str) -> bool:
    return float(np.linalg.norm(np.asarray(center, float)[:2])) < CLASS_RANGE[name]


def gt_boxes(records: Sequence[SampleRecord], group: str) -> list[list[_Box]]:
    out = []
    for s, r in enumerate(records):
        b, keep = r.boxes, []
        for i in range(len(b)):
            name = NAME_MAP[class_name(b.label[i])]
            if name == group and b.num_pts[i] > 0 and _in_range(b.center[i], name):
                mask = np.asarray(r.agent_future_mask[i], bool)
                keep.append(_Box(s, np.asarray(b.center[i, :2], float), np.asarray(r.agent_future[i], float)[mask]))
        out.append(keep)
    return out


def pred_boxes(records: Sequence[SampleRecord], preds: Mapping[str, Sequence[AgentPrediction]], group: str) -> list[_Box]:
    """Predictions of a group in submission order (sample by sample, agents in file order)."""
    out = []
    for s, r in enumerate(records):
        for a in preds.get(r.token, ()):
            name = NAME_MAP[class_name(a.label)]
            if name == group and a.score >= SCORE_TH and _in_range(a.center, name):
                out.append(_Box(s, np.asarray(a.center, float)[:2], np.asarray(a.trajectories, float), float(a.score)))
    return out


def prediction_metrics(gt: np.ndarray, pred: np.ndarray) -> tuple[float, float, float]:
    """(S, 2) GT future, (K, T, 2) modes -> (minADE, minFDE, miss); zeros when S == 0."""
    if len(gt) == 0:
        return 0.0, 0.0, 0.0
    d = np.linalg.norm(pred[:, :len(gt)] - gt[None], axis=2)  # (K, S)
    return float(d.mean(axis=1).min()), float(d[:, -1].min()), float(d.max(axis=1).min() > MISS_TH)


def traj_fde(gt: np.ndarray, pred: np.ndarray) -> float:
    if len(gt) == 0:
        return float("inf")
    t = min(len(gt), FINAL_STEP) - 1
    return float(np.linalg.norm(gt[t][None] - pred[:, t], axis=-1).min())


def _order(preds: list[_Box]) -> list[int]:
    return [i for _, i in sorted((p.score, i) for i, p in enumerate(preds))][::-1]


def _nearest(p: _Box, gts: list[_Box], taken: set) -> tuple[int | None, float]:
    best, best_d = None, np.inf
    for j, g in enumerate(gts):
        if (p.sample, j) not in taken:
            d = float(np.linalg.norm(g.center - p.center))
            if d < best_d:
                best, best_d = j, d
    return best, best_d


class _MetricData:
    """What the devkit's `calc_tp` reads: the resampled errors and `max_recall_ind`."""

    def __init__(self, confidence: np.ndarray, errors: dict[str, np.ndarray]):
        nz = np.nonzero(confidence)[0]
        self.max_recall_ind = int(nz[-1]) if len(nz) else 0
        for k, v in errors.items():
            setattr(self, k, v)


def score_group(gts: list[list[_Box]], preds: list[_Box]) -> dict:
    from nuscenes.eval.common.utils import cummean
    from nuscenes.eval.detection.algo import calc_tp
    npos = sum(len(g) for g in gts)
    order, taken, tp, conf, match = _order(preds), set(), [], [], {"conf": [], "ade": [], "fde": [], "mr": []}
    for i in order:
        j, d = _nearest(preds[i], gts[preds[i].sample], taken)
        tp.append(int(d < DIST_TH))
        conf.append(preds[i].score)
        if d < DIST_TH:
            taken.add((preds[i].sample, j))
            ade, fde, mr = prediction_metrics(gts[preds[i].sample][j].traj, preds[i].traj)
            for k, v in (("conf", preds[i].score), ("ade", ade), ("fde", fde), ("mr", mr)):
                match[k].append(v)
    n_fp = len(tp) - sum(tp)
    out = {"minADE": None, "minFDE": None, "MR": None, "EPA": None, "num_gt": npos, "num_tp": sum(tp), "num_fp": n_fp}
    if npos == 0 or not match["ade"]:
        return out
    rec = np.cumsum(tp).astype(float) / float(npos)
    rec_i = np.linspace(0, 1, NELEM)
    conf_i = np.interp(rec_i, rec, np.asarray(conf, float), right=0)
    mconf = np.asarray(match["conf"], float)[::-1]
    errs = {f"{k}_err": np.interp(conf_i[::-1], mconf, cummean(np.asarray(match[k], float))[::-1])[::-1]
            for k in ("ade", "fde", "mr")}
    md = _MetricData(conf_i, errs)
    out.update(minADE=calc_tp(md, MIN_RECALL, "ade_err"), minFDE=calc_tp(md, MIN_RECALL, "fde_err"),
               MR=calc_tp(md, MIN_RECALL, "mr_err"), EPA=(_epa_hits(gts, preds, order) - 0.5 * n_fp) / npos)
    return out


def _epa_hits(gts: list[list[_Box]], preds: list[_Box], order: list[int]) -> int:
    taken, hits = set(), 0
    for i in order:
        j, d = _nearest(preds[i], gts[preds[i].sample], taken)
        if j is not None and d < DIST_TH and traj_fde(gts[preds[i].sample][j].traj, preds[i].traj) < 2.0:
            taken.add((preds[i].sample, j))
            hits += 1
    return hits


def evaluate(records: Iterable[SampleRecord], preds: Mapping[str, Sequence[AgentPrediction]]) -> dict:
    """metrics.json protocols.motion.sparsedrive block."""
    records = list(records)
    out = {"protocol": LABEL, "reference": REFERENCE, "frame": "ego (errors are frame-independent)"}
    for g in GROUPS:
        out[g] = score_group(gt_boxes(records, g), pred_boxes(records, preds, g))
    return out
