"""3D multi-object tracking (Table V): our submission writer and a wrapper around the devkit's TrackingEval.

Protocol (../shared/notes/metrics.md, "Table III ... and Table V"): the official nuscenes-devkit
`TrackingEval` with the `tracking_nips_2019` config gives AMOTA, AMOTP, recall and IDS (plus MOTA,
MOTP, ... which we pass on). Submission: the 7 tracking classes only (no barrier, traffic cone,
construction vehicle), boxes with score >= 0.2, `tracking_id` = the instance id that the model's
instance memory carries (a negative id is not a track), at most 500 boxes per sample (the devkit's
limit), every sample of the split present. Boxes go to the global frame as in `detection.py`.

An all-empty submission crashes the devkit; we score it ourselves with the config's worst values
(AMOTA 0, AMOTP 2 m, recall 0) and IDS 0, and say so in `scored_by`.
"""
from __future__ import annotations

import tempfile
from dataclasses import dataclass

import numpy as np

from rctad.config import DETECTION_CLASSES, TRACKING_CLASSES
from rctad.data.records import SampleRecord
from rctad.evaluation import devkit
from rctad.evaluation.block import known_and_extra
from rctad.evaluation.detection import META, boxes_to_global

PROTOCOL = "nuScenes devkit TrackingEval (tracking_nips_2019)"
SCORE_THRESHOLD = 0.2
MAX_BOXES = 500
EXTRA_METRICS = ("mota", "motp", "motar", "mt", "ml", "fp", "fn", "frag", "tid", "lgd")


def tracking_entries(record: SampleRecord, boxes: np.ndarray, scores: np.ndarray, labels: np.ndarray,
                     track_ids, score_threshold: float = SCORE_THRESHOLD) -> list[dict]:
    """One sample's tracked boxes (ego frame; labels index DETECTION_CLASSES) -> devkit tracking boxes."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 9)
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    labels = np.asarray(labels).reshape(-1)
    ids = list(track_ids)
    keep = [i for i in np.argsort(-scores, kind="stable")
            if DETECTION_CLASSES[int(labels[i])] in TRACKING_CLASSES and scores[i] >= score_threshold
            and _is_track(ids[i])][:MAX_BOXES]
    placed = boxes_to_global(boxes[keep], record.ego_to_global)
    return [{"sample_token": record.token, **placed[k], "tracking_id": str(ids[i]),
             "tracking_name": DETECTION_CLASSES[int(labels[i])], "tracking_score": float(scores[i])}
            for k, i in enumerate(keep)]


def _is_track(track_id) -> bool:
    if track_id is None:
        return False
    if isinstance(track_id, str):
        return track_id != ""
    return int(track_id) >= 0


def make_submission(results: dict[str, list[dict]]) -> dict:
    return {"meta": dict(META), "results": results}


@dataclass
class TrackingResult:
    AMOTA: float | None
    AMOTP: float | None
    recall: float | None
    IDS: float | None
    num_samples: int
    num_boxes: int
    samples_added_empty: int = 0
    samples_dropped: int = 0
    scored_by: str = "nuscenes-devkit 1.2.0"
    eval_set: str = ""
    extra: dict | None = None       # the devkit's other metrics (MOTA, MOTP, ...), written after the rest
    protocol: str = PROTOCOL

    KEYS = ("protocol", "AMOTA", "AMOTP", "recall", "IDS", "num_samples", "num_boxes", "samples_added_empty",
            "samples_dropped", "scored_by", "eval_set")

    def to_dict(self) -> dict:
        """metrics.json's "tracking" block (docs/interfaces.md §4), `KEYS` in order, then `extra`."""
        return {"protocol": self.protocol, "AMOTA": self.AMOTA, "AMOTP": self.AMOTP, "recall": self.recall,
                "IDS": self.IDS, "num_samples": self.num_samples, "num_boxes": self.num_boxes,
                "samples_added_empty": self.samples_added_empty, "samples_dropped": self.samples_dropped,
                "scored_by": self.scored_by, "eval_set": self.eval_set, **(self.extra or {})}

    @classmethod
    def from_dict(cls, d: dict) -> "TrackingResult":
        """The record of a "tracking" block (every key of `KEYS`; the others into `extra`)."""
        return cls(d["AMOTA"], d["AMOTP"], d["recall"], d["IDS"], d["num_samples"], d["num_boxes"],
                   d["samples_added_empty"], d["samples_dropped"], d["scored_by"], d["eval_set"],
                   extra=known_and_extra(d, cls.KEYS) or None, protocol=d["protocol"])


def in_scene_token_order(ev) -> None:
    """Put the devkit's tracks in scene-token order, in place.

    `nuscenes.eval.tracking.loaders.create_tracks` collects the scenes in a `set`, so the order in which
    `TrackingEvaluation.accumulate` visits them, and with it the float sums behind MOTP / AMOTP, follows
    the string hash of the process (PYTHONHASHSEED): the same predictions scored twice differed in the
    last digit of AMOTP. Every order is one the devkit itself may take; a fixed one makes the metrics
    the same in every process. The defaultdicts stay defaultdicts (a scene without predictions reads as
    empty, as in the devkit)."""
    for name in ("tracks_gt", "tracks_pred"):
        tracks = getattr(ev, name)
        ordered = type(tracks)(tracks.default_factory) if hasattr(tracks, "default_factory") else {}
        ordered.update(sorted(tracks.items()))
        setattr(ev, name, ordered)


def evaluate_tracking(submission: dict, dataroot: str, version: str, split: str) -> TrackingResult:
    """Run TrackingEval (plots off, output in a temp dir) on `split`; see the module doc for empty runs."""
    from nuscenes.eval.common.config import config_factory
    from nuscenes.eval.tracking.evaluate import TrackingEval
    cfg = config_factory("tracking_nips_2019")
    with devkit.devkit_split(dataroot, version, split) as (ds, _):
        sub, added, dropped = devkit.complete_submission(submission, ds.sample_tokens)
        n_boxes = devkit.count_boxes(sub)
        if n_boxes == 0:
            w = cfg.metric_worst
            return TrackingResult(w["amota"], w["amotp"], w["recall"], 0.0, len(ds.sample_tokens), 0, added,
                                  dropped, "rctad (empty submission: scored as the config's worst values, "
                                  "the devkit cannot run on it)", ds.eval_set)
        with tempfile.TemporaryDirectory(prefix="rctad_trk_") as tmp, devkit.quiet("tracking submission"):
            path = devkit.write_submission(sub, tmp)
            ev = TrackingEval(cfg, path, ds.eval_set, tmp, ds.version, ds.dataroot, verbose=False)
            in_scene_token_order(ev)
            metrics, _ = ev.evaluate()
            m = metrics.serialize()
    f = devkit.finite_or_none
    return TrackingResult(f(m["amota"]), f(m["amotp"]), f(m["recall"]), f(m["ids"]), len(ds.sample_tokens),
                          n_boxes, added, dropped, eval_set=ds.eval_set,
                          extra={k.upper(): f(m.get(k)) for k in EXTRA_METRICS})
