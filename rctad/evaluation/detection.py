"""3D detection (Table III): our devkit submission writer and a wrapper around the devkit's DetectionEval.

Protocol (../shared/notes/metrics.md, "Table III"): the official nuscenes-devkit `DetectionEval` with
the `detection_cvpr_2019` config computes mAP, NDS, per-class AP and the TP errors; we never
re-implement it. Submission: at most 300 boxes per sample (the highest scores), no score threshold,
every sample token of the split present (`rctad.evaluation.devkit`).

The writer takes ego-frame boxes (x, y, z, w, l, h, yaw, vx, vy), as the model decodes them, and moves
them into the global frame with the record's `ego_to_global`: centre by the full transform, rotation
R_ego_to_global @ R_z(yaw) as a [w, x, y, z] quaternion, velocity rotated (not translated).
Attributes, which the model does not predict, follow the common convention from the box's speed
(> 0.2 m/s: moving / with rider); barriers and cones have none.

A submission without a single box crashes the devkit, so we score it ourselves as what it is: mAP 0,
NDS 0, every AP 0 and every TP error 1 (the devkit's own value for a class without predictions);
`scored_by` says so.
"""
from __future__ import annotations

import tempfile
from dataclasses import dataclass, field

import numpy as np

from rctad.config import DETECTION_CLASSES
from rctad.data.records import SampleRecord
from rctad.evaluation import devkit
from rctad.evaluation.block import known_and_extra
from rctad.geometry import matrix_to_quat

PROTOCOL = "nuScenes devkit DetectionEval (detection_cvpr_2019)"
MAX_BOXES = 300
MOVING_SPEED = 0.2  # m/s
TP_NAMES = {"trans_err": "mATE", "scale_err": "mASE", "orient_err": "mAOE", "vel_err": "mAVE", "attr_err": "mAAE"}
META = {"use_camera": True, "use_lidar": False, "use_radar": False, "use_map": False, "use_external": False}


def default_attribute(name: str, velocity_xy) -> str:
    """Attribute from the class and the speed (the model predicts none)."""
    moving = float(np.linalg.norm(np.nan_to_num(np.asarray(velocity_xy, float)))) > MOVING_SPEED
    if name in ("car", "truck", "bus", "trailer", "construction_vehicle"):
        return "vehicle.moving" if moving else "vehicle.parked"
    if name == "pedestrian":
        return "pedestrian.moving" if moving else "pedestrian.standing"
    if name in ("bicycle", "motorcycle"):
        return "cycle.with_rider" if moving else "cycle.without_rider"
    return ""


def boxes_to_global(boxes: np.ndarray, ego_to_global: np.ndarray) -> list[dict]:
    """(N, 9) ego-frame boxes -> N dicts of global translation, size, rotation, velocity."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 9)
    pose = np.asarray(ego_to_global, dtype=np.float64)  # (4, 4)
    rot = pose[:3, :3]
    out = []
    for b in boxes:
        c, s = np.cos(b[6]), np.sin(b[6])
        r_yaw = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        vel = rot @ np.array([b[7], b[8], 0.0])
        out.append({"translation": [float(v) for v in (rot @ b[:3] + pose[:3, 3])],
                    "size": [float(v) for v in b[3:6]], "rotation": matrix_to_quat(rot @ r_yaw),
                    "velocity": [float(vel[0]), float(vel[1])]})
    return out


def detection_entries(record: SampleRecord, boxes: np.ndarray, scores: np.ndarray, labels: np.ndarray,
                      attributes: list[str] | None = None, max_boxes: int = MAX_BOXES) -> list[dict]:
    """One sample's predictions (ego frame; labels index DETECTION_CLASSES) -> devkit detection boxes."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 9)
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    labels = np.asarray(labels).reshape(-1)
    keep = np.argsort(-scores, kind="stable")[:max_boxes]
    placed = boxes_to_global(boxes[keep], record.ego_to_global)
    out = []
    for k, i in enumerate(keep):
        name = DETECTION_CLASSES[int(labels[i])]
        attr = attributes[i] if attributes is not None else default_attribute(name, boxes[i, 7:9])
        out.append({"sample_token": record.token, **placed[k], "detection_name": name,
                    "detection_score": float(scores[i]), "attribute_name": attr})
    return out


def make_submission(results: dict[str, list[dict]]) -> dict:
    return {"meta": dict(META), "results": results}


@dataclass
class DetectionResult:
    mAP: float
    NDS: float
    per_class_AP: dict[str, float]
    tp_errors: dict[str, float | None]
    num_samples: int
    num_boxes: int
    samples_added_empty: int = 0
    samples_dropped: int = 0
    scored_by: str = "nuscenes-devkit 1.2.0"
    eval_set: str = ""
    extra: dict = field(default_factory=dict)
    protocol: str = PROTOCOL

    KEYS = ("protocol", "mAP", "NDS", "per_class_AP", "tp_errors", "num_samples", "num_boxes",
            "samples_added_empty", "samples_dropped", "scored_by", "eval_set")

    def to_dict(self) -> dict:
        """metrics.json's "detection" block (docs/interfaces.md §4), `KEYS` in order, then `extra`."""
        return {"protocol": self.protocol, "mAP": self.mAP, "NDS": self.NDS, "per_class_AP": self.per_class_AP,
                "tp_errors": self.tp_errors, "num_samples": self.num_samples, "num_boxes": self.num_boxes,
                "samples_added_empty": self.samples_added_empty, "samples_dropped": self.samples_dropped,
                "scored_by": self.scored_by, "eval_set": self.eval_set, **self.extra}

    @classmethod
    def from_dict(cls, d: dict) -> "DetectionResult":
        """The record of a "detection" block (every key of `KEYS`; the others into `extra`)."""
        return cls(d["mAP"], d["NDS"], d["per_class_AP"], d["tp_errors"], d["num_samples"], d["num_boxes"],
                   d["samples_added_empty"], d["samples_dropped"], d["scored_by"], d["eval_set"],
                   extra=known_and_extra(d, cls.KEYS), protocol=d["protocol"])


def empty_result(num_samples: int, added: int, dropped: int, eval_set: str) -> DetectionResult:
    """What the devkit would report for no predictions, had it not crashed."""
    return DetectionResult(0.0, 0.0, {c: 0.0 for c in DETECTION_CLASSES}, {v: 1.0 for v in TP_NAMES.values()},
                           num_samples, 0, added, dropped,
                           "rctad (empty submission: scored as zeros, the devkit cannot run on it)", eval_set)


def evaluate_detection(submission: dict, dataroot: str, version: str, split: str) -> DetectionResult:
    """Run DetectionEval (plots off, output in a temp dir) on `split`; see the module doc for empty runs."""
    from nuscenes.eval.common.config import config_factory
    from nuscenes.eval.detection.evaluate import DetectionEval
    with devkit.devkit_split(dataroot, version, split) as (ds, nusc):
        sub, added, dropped = devkit.complete_submission(submission, ds.sample_tokens)
        n_boxes = devkit.count_boxes(sub)
        if n_boxes == 0:
            return empty_result(len(ds.sample_tokens), added, dropped, ds.eval_set)
        with tempfile.TemporaryDirectory(prefix="rctad_det_") as tmp, devkit.quiet("detection submission"):
            path = devkit.write_submission(sub, tmp)
            ev = DetectionEval(nusc, config_factory("detection_cvpr_2019"), path, ds.eval_set, tmp, verbose=False)
            metrics, _ = ev.evaluate()
            m = metrics.serialize()
    return DetectionResult(
        float(m["mean_ap"]), float(m["nd_score"]),
        {c: devkit.finite_or_none(m["mean_dist_aps"][c]) for c in DETECTION_CLASSES},
        {TP_NAMES[k]: devkit.finite_or_none(v) for k, v in m["tp_errors"].items()},
        len(ds.sample_tokens), n_boxes, added, dropped, eval_set=ds.eval_set)
