"""Small fake run directories in the format of docs/interfaces.md sections 3-4, for tests.

The numbers are seeded random draws, not results. Layouts follow what `rctad.evaluation` writes:
a run (`config.toml`, `metrics.json`, `predictions/`, `reliability.csv`), a corruption grid
(`clean/`, `<type>-s<severity>/`, `grid.json`, `robustness.json` made by `rctad.evaluation.grid_summary.summarise`),
an ablation (`<variant>/` + `ablation.json`) and a bench run (`metrics.json` with `runtime` only).
`write_dataroot` writes the few nuScenes tables the report's figures read (not a full dataset)
and one small JPEG per camera and sample; poses and boxes agree with the predictions written here.
"""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from rctad.config import CAMERAS, DETECTION_CLASSES, MAP_CLASSES, SEG_CLASSES, build_config, to_toml
from rctad.geometry import apply_transform, make_transform, matrix_to_quat, yaw_to_quat

SCENES, FRAMES = 2, 6
PLANNER_INPUTS = ("camera images, the driving command, and the past ego positions of the last 3 key frames "
                  "in the current ego frame; no CAN-bus ego status and nothing from the future")
HORIZON_STEPS = {"1s": 2, "2s": 4, "3s": 6}
IMAGE_HW = (90, 160)
CAM_YAWS = {"CAM_FRONT": 0.0, "CAM_FRONT_RIGHT": -55.0, "CAM_BACK_RIGHT": -110.0, "CAM_BACK": 180.0,
            "CAM_BACK_LEFT": 110.0, "CAM_FRONT_LEFT": 55.0}


def sample_tokens() -> list[tuple[str, int, int]]:
    """(token, scene index, frame index) of the fake val split, scene-ordered."""
    return [(f"tok{s:02d}{f:02d}" + "0" * 24, s, f) for s in range(SCENES) for f in range(FRAMES)]


def ego_to_global(scene: int, frame: int) -> np.ndarray:
    """(4, 4) pose of the fake ego: driving along a yawed line, 5 m per frame."""
    yaw = 0.3 + 0.5 * scene
    start = np.array([300.0 + 100 * scene, 600.0, 0.0])
    pos = start + 5.0 * frame * np.array([np.cos(yaw), np.sin(yaw), 0.0])
    return make_transform(yaw_to_quat(yaw), pos)


def gt_boxes(scene: int, frame: int) -> list[dict]:
    """Ego-frame GT boxes of one sample: (center, wlh, yaw, name, instance)."""
    rng = np.random.default_rng(1000 + 10 * scene + frame)
    out = []
    for i in range(6):
        name = DETECTION_CLASSES[i % len(DETECTION_CLASSES)]
        x, y = rng.uniform(-25, 35), rng.uniform(-15, 15)
        wlh = [0.7, 0.7, 1.7] if name == "pedestrian" else [1.9, 4.5, 1.6]
        out.append({"center": [x, y, 0.8], "wlh": wlh, "yaw": float(rng.uniform(-0.5, 0.5)), "name": name,
                    "instance": f"inst{scene}{i}"})
    return out


def _atomic_json(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=1))


def _per_step(rng, base: float, steps: int = 6) -> np.ndarray:
    return np.cumsum(rng.uniform(0.5, 1.5, steps)) * base / steps


def _horizons(per_step: np.ndarray, averaged: bool) -> dict:
    vals = {h: float(per_step[:n].mean() if averaged else per_step[n - 1]) for h, n in HORIZON_STEPS.items()}
    vals["avg"] = float(np.mean(list(vals.values())))
    return vals


def fake_metrics(name: str, seed: int, *, quality: float = 1.0, corruption: dict | None = None,
                 variant: dict | None = None, dataroot: str = "", drop: tuple[str, ...] = ()) -> dict:
    """A metrics.json dict; `quality` in (0, 1] scales how good the numbers are."""
    rng = np.random.default_rng(seed)
    q = quality
    l2, col = _per_step(rng, 1.2 / q), _per_step(rng, 0.6 / q)
    cv, cv_col = _per_step(rng, 2.0), _per_step(rng, 0.9)
    var = {"rca": True, "filo": True, "tau": 0.85, "alphas": [0.25, 0.30, 0.15, 0.20, 0.10], "max_iters": 3,
           "planner": True, "temporal_lstm": True, **(variant or {})}
    metrics = {
        "run": {"name": name, "checkpoint": "runs/train/final.pt", "preset": "tiny", "version": "v1.0-mini",
                "split": "mini_val", "dataroot": dataroot, "seed": 0, "device": "cpu", "corruption": corruption,
                "wall_s": 12.5, "backbone": "R18", "input_hw": [128, 352], "variant": var},
        "detection": {"protocol": "nuScenes devkit DetectionEval (detection_cvpr_2019)",
                      "mAP": 0.3 * q, "NDS": 0.4 * q,
                      "per_class_AP": {c: float(rng.uniform(0.1, 0.6) * q) for c in DETECTION_CLASSES},
                      "tp_errors": {"mATE": 0.7, "mASE": 0.3, "mAOE": 0.6, "mAVE": 0.9, "mAAE": 0.3}},
        "tracking": {"protocol": "nuScenes devkit TrackingEval (tracking_nips_2019)", "AMOTA": 0.2 * q,
                     "AMOTP": 1.5 / q, "recall": 0.4 * q, "IDS": int(rng.integers(10, 100))},
        "planning": {"protocol": "VAD/ST-P3 (averaged)", "collision_variant": "SparseDrive box-polygon",
                     "ego_status_input": False, "L2": _horizons(l2, True), "collision": _horizons(col, True),
                     "uniad": {"protocol": "UniAD (at t)", "L2": _horizons(l2, False), "collision": _horizons(col, False)},
                     "baseline_cv": {"protocol": "VAD/ST-P3 (averaged)", "L2": _horizons(cv, True),
                                     "collision": _horizons(cv_col, True)},
                     "num_samples": 10, "num_skipped": 2, "num_missing": 0, "planner_inputs": PLANNER_INPUTS},
        "motion": {"protocol": "UniAD/ViP3D motion (greedy by score, 2 m; plain mean over matches)",
                   "car": {"minADE": 0.9 / q, "minFDE": 1.6 / q, "MR": 0.3 / (1 + q), "EPA": 0.3 * q, "num_gt": 40},
                   "pedestrian": {"minADE": 1.0 / q, "minFDE": 1.8 / q, "MR": 0.35 / (1 + q), "EPA": 0.2 * q, "num_gt": 20}},
        "segmentation": {"protocol": "IoU accumulated over the split (total intersection / total union per class)",
                         "grid": {"range_m": 51.2, "hw": [50, 50], "resolution_m": [2.048, 2.048],
                                  "frame": "ego, row +x forward, column +y left"},
                         "IoU": {c: float(rng.uniform(0.2, 0.7) * q) for c in SEG_CLASSES}},
        "mapping": {"protocol": "MapTR/VectorMapNet Chamfer AP", "AP": {c: {"0.5": 0.1, "1.0": 0.2, "1.5": 0.3} for c in MAP_CLASSES},
                    "mAP": 0.2 * q},
        "reliability": ({"mean_R": 0.8 * q, "mean_iters": 0.5, "routes": {"reliable": 8, "repaired": 4}, "auroc": None}
                        if var["rca"] else {"mean_R": None, "mean_iters": None, "routes": {"off": 12}, "auroc": None}),
        "runtime": None,
    }
    metrics["segmentation"]["mIoU"] = float(np.mean(list(metrics["segmentation"]["IoU"].values())))
    bands = {}
    for k, band in enumerate(("0-15 m", "15-30 m", "30-51.2 m")):
        iou = {c: v * (1 - 0.3 * k) for c, v in metrics["segmentation"]["IoU"].items()}
        bands[band] = {"IoU": iou, "mIoU": float(np.mean(list(iou.values())))}
    metrics["segmentation"]["by_range"] = {"distance": "max(|x|, |y|) of the cell centre, ego frame", "bands": bands}
    for key in drop:  # "planning" drops a section, "planning.L2.3s" one value
        parts = key.split(".")
        target = metrics
        for p in parts[:-1]:
            target = target[p]
        target.pop(parts[-1], None)
    return metrics


def write_predictions(pred: Path, seed: int) -> None:
    """detection.json / tracking.json (global frame), planning / motion / mapping jsonl, segmentation.npz."""
    rng = np.random.default_rng(seed)
    det, trk, plan, motion, mapping, seg = {}, {}, [], [], [], []
    for token, s, f in sample_tokens():
        e2g = ego_to_global(s, f)
        ego_yaw = np.arctan2(e2g[1, 0], e2g[0, 0])
        boxes, agents = [], []
        for b in gt_boxes(s, f):
            c = np.asarray(b["center"]) + np.r_[rng.normal(0, 0.3, 2), 0.0]
            g = apply_transform(e2g, c[None])[0]
            score = float(rng.uniform(0.35, 0.95))
            boxes.append({"sample_token": token, "translation": g.tolist(), "size": b["wlh"],
                          "rotation": yaw_to_quat(b["yaw"] + ego_yaw), "velocity": [0.0, 0.0],
                          "detection_name": b["name"], "detection_score": score, "attribute_name": ""})
            heading = np.array([np.cos(b["yaw"]), np.sin(b["yaw"])])
            modes = [[(c[:2] + heading * (k + 1) * (1.0 + 0.2 * m) + np.array([0, 0.15 * m * (k + 1)])).tolist()
                      for k in range(12)] for m in range(6)]
            agents.append({"center": c[:2].tolist(), "score": score, "label": DETECTION_CLASSES.index(b["name"]),
                           "trajectories": modes, "mode_scores": rng.dirichlet(np.ones(6)).tolist()})
        det[token] = boxes
        trk[token] = [{**{k: v for k, v in b.items() if k not in ("detection_name", "detection_score", "attribute_name")},
                       "tracking_id": f"t{i}", "tracking_name": b["detection_name"], "tracking_score": b["detection_score"]}
                      for i, b in enumerate(boxes) if b["detection_name"] not in ("barrier", "traffic_cone", "construction_vehicle")]
        steps = np.arange(1, 7)[:, None]
        per_cmd = [np.hstack([steps * 2.2, -0.1 * steps ** 2]), np.hstack([steps * 2.2, 0.1 * steps ** 2]),
                   np.hstack([steps * 2.5, 0.0 * steps])]
        plan.append({"sample_token": token, "command": 2, "plan": per_cmd[2].tolist(),
                     "plans_per_command": [p.tolist() for p in per_cmd]})
        motion.append({"sample_token": token, "agents": agents})
        xs = np.linspace(-30, 30, 20)
        mapping.append({"sample_token": token, "polylines": [
            {"label": 2, "score": 0.9, "points": np.stack([xs, np.full(20, 6.0)], 1).tolist()},
            {"label": 2, "score": 0.8, "points": np.stack([xs, np.full(20, -6.0)], 1).tolist()},
            {"label": 1, "score": 0.7, "points": np.stack([xs, np.zeros(20)], 1).tolist()},
            {"label": 0, "score": 0.6, "points": np.stack([np.full(20, 14.0), np.linspace(-6, 6, 20)], 1).tolist()}]})
        mask = np.zeros((6, 50, 50), dtype=np.uint8)
        mask[0, :, 19:31] = 1                       # a drivable band along +x
        mask[2, :, 31:34] = mask[2, :, 16:19] = 1   # walkways on both sides
        seg.append(mask)
    pred.mkdir(parents=True, exist_ok=True)
    meta = {"use_camera": True, "use_lidar": False, "use_radar": False, "use_map": False, "use_external": False}
    _atomic_json(pred / "detection.json", {"meta": meta, "results": det})
    _atomic_json(pred / "tracking.json", {"meta": meta, "results": trk})
    for fname, rows in (("planning.jsonl", plan), ("motion.jsonl", motion), ("mapping.jsonl", mapping)):
        (pred / fname).write_text("".join(json.dumps(r) + "\n" for r in rows))
    np.savez(pred / "segmentation.npz", tokens=np.array([t for t, _, _ in sample_tokens()]),
             pred=np.stack(seg), grid=np.array([51.2, 50, 50]))


def write_reliability(path: Path, seed: int, corruption: dict | None, rca: bool = True) -> None:
    """reliability.csv: corrupted frames in bursts of two from frame 2 (every other pair), R lower there."""
    rng = np.random.default_rng(seed)
    lines = ["scene,frame,timestamp,sample_token,iou,conf,entropy,stability,clarity,R,route,iters,corruption,corrupted"]
    for token, s, f in sample_tokens():
        hit = corruption is not None and f >= 2 and (f // 2) % 2 == 1
        drop = 0.35 * corruption["severity"] / 5 + 0.1 if hit else 0.0
        cues = np.clip(rng.uniform(0.75, 0.98, 5) - drop, 0, 1)
        r = float(np.dot([0.25, 0.30, 0.15, 0.20, 0.10], cues))
        route = ("repaired" if r < 0.85 else "reliable") if rca else "off"
        iters = int(rng.integers(1, 4)) if route == "repaired" else 0
        # RCA off: the runner writes empty cue and R cells (no score exists), route "off", 0 iterations
        cells = [f"{cues[0]:.5f}", f"{cues[1]:.5f}", f"{1 - cues[2]:.5f}", f"{cues[3]:.5f}", f"{cues[4]:.5f}",
                 f"{r:.5f}"] if rca else [""] * 6
        lines.append(f"scene-{s + 1:04d},{f},{1_500_000_000 + s * 100_000_000 + f * 500_000},{token},"
                     + ",".join(cells) + f",{route},{iters},{corruption['type'] if corruption else ''},{int(hit)}")
    path.write_text("\n".join(lines) + "\n")


def write_run(path: Path, name: str, seed: int = 0, *, quality: float = 1.0, corruption: dict | None = None,
              variant: dict | None = None, dataroot: Path | str = "", drop: tuple[str, ...] = (),
              predictions: bool = True) -> Path:
    """One run directory; returns its path."""
    path.mkdir(parents=True, exist_ok=True)
    overrides = {"data.dataroot": str(dataroot)}
    for key, cfg_key in (("rca", "rca.enabled"), ("filo", "rca.filo"), ("tau", "rca.tau"), ("alphas", "rca.alphas"),
                         ("planner", "planner.enabled"), ("det_seg_head", "model.det_seg_head")):
        if variant and key in variant:
            overrides[cfg_key] = variant[key]
    (path / "config.toml").write_text(to_toml(build_config("tiny", overrides=overrides)))
    metrics = fake_metrics(name, seed, quality=quality, corruption=corruption, variant=variant,
                           dataroot=str(dataroot), drop=drop)
    _atomic_json(path / "metrics.json", metrics)
    if predictions:
        write_predictions(path / "predictions", seed)
    write_reliability(path / "reliability.csv", seed, corruption, rca=metrics["run"]["variant"]["rca"])
    if corruption is not None and metrics["run"]["variant"]["rca"]:  # as the runner: AUROC of 1 - R_t
        from rctad.evaluation.robustness import reliability_auroc
        rel = np.genfromtxt(path / "reliability.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
        metrics["reliability"]["auroc"] = reliability_auroc(rel["R"], rel["corrupted"].astype(bool))
    _atomic_json(path / "metrics.json", metrics)
    return path


def write_grid(path: Path, name: str, *, rca: bool = True, corruptions=("motion_blur", "low_light"),
               severities=(1, 3, 5), seed: int = 10, dataroot: Path | str = "", robustness: bool = True,
               skip: tuple[str, ...] = ()) -> Path:
    """A corruption grid; `skip` lists condition tags listed in grid.json whose run directory is not written."""
    from rctad.evaluation.grid_summary import summarise

    runs = {}
    todo = [("clean", None)] + [(f"{c}-s{s}", {"type": c, "severity": s, "frames": "bursts:2:4", "cameras": "all"})
                                for c in corruptions for s in severities]
    for i, (tag, corr) in enumerate(todo):
        quality = 1.0 if corr is None else 1.0 - corr["severity"] * (0.05 if rca else 0.1)
        if tag not in skip:
            write_run(path / tag, f"{name}/{tag}", seed + i, quality=quality, corruption=corr,
                      variant={"rca": rca}, dataroot=dataroot, predictions=corr is None)
            runs[tag] = {"dir": tag, "metrics": json.loads((path / tag / "metrics.json").read_text()), "corruption": corr}
    _atomic_json(path / "grid.json", {"spec": {"corrupt": ",".join(corruptions), "severities": list(severities),
                                               "frames": "bursts:2:4", "cameras": "all", "baseline": None},
                                      "conditions": {t: {"dir": t, "corruption": c} for t, c in todo}})
    if robustness:
        _atomic_json(path / "robustness.json", summarise(runs, None))
    return path


def write_ablation(path: Path, variants: list, seed: int = 50, dataroot: Path | str = "") -> Path:
    """An ablation directory of `rctad.ablation.Variant`s, evaluated as one fake run each."""
    keys = {"rca.enabled": "rca", "rca.filo": "filo", "rca.tau": "tau", "rca.alphas": "alphas",
            "planner.enabled": "planner", "model.det_seg_head": "det_seg_head"}
    rows = []
    for i, v in enumerate(variants):
        variant = {keys[k]: (list(x) if isinstance(x, tuple) else x) for k, x in v.overrides.items()}
        quality = 0.9 if (variant.get("rca") is False or variant.get("filo") is False) else 1.0 - abs(variant.get("tau", 0.85) - 0.85)
        drop = ("detection", "segmentation") if variant.get("det_seg_head") is False else ()
        m = write_run(path / v.name, f"{path.name}/{v.name}", seed + i, quality=quality, variant=variant,
                      dataroot=dataroot, drop=drop, predictions=False)
        nds = json.loads((m / "metrics.json").read_text()).get("detection", {}).get("NDS")
        rows.append({"variant": v.name, "table": v.table, "description": v.description,
                     "how": "inference-time removal (not retrained)" if v.learned else "inference-time switch",
                     "overrides": {k: list(x) if isinstance(x, tuple) else x for k, x in v.overrides.items()},
                     "dir": v.name, "NDS": nds, "mAP": None})
    _atomic_json(path / "ablation.json", {"checkpoint": "runs/train/final.pt", "variants": rows})
    return path


def write_bench(path: Path) -> Path:
    """A `rctad bench` directory: metrics.json with run info and runtime only."""
    path.mkdir(parents=True, exist_ok=True)
    (path / "config.toml").write_text(to_toml(build_config("tiny")))
    _atomic_json(path / "metrics.json", {
        "run": {"name": path.name, "checkpoint": "runs/train/final.pt", "preset": "tiny", "backbone": "R18",
                "input_hw": [128, 352], "device": "cpu", "batch_size": 1},
        "runtime": {"device": "cpu (2 threads)", "params_M": 14.2, "GFLOPs": 31.7, "latency_ms": 412.3, "fps": 2.43,
                    "peak_memory_GB": 0.61, "memory_kind": "cpu_peak_rss", "warmup": 3, "iters": 10,
                    "precision": "bf16"}})
    return path


def _camera_image(channel: str, frame: int) -> np.ndarray:
    """(H, W, 3) uint8 BGR: sky over a grey road, a different tint per camera."""
    h, w = IMAGE_HW
    img = np.zeros((h, w, 3), dtype=np.uint8)
    tint = CAMERAS.index(channel) * 20
    img[: h // 2] = (200, 160 + tint // 2, 120)
    img[h // 2:] = (90 + tint // 3, 90, 90)
    cv2.line(img, (w // 2, h // 2), (w // 2 + 3 * frame, h - 1), (230, 230, 230), 1)
    return img


def _cam_to_ego(channel: str) -> np.ndarray:
    """(4, 4) camera (x right, y down, z forward) -> ego (x forward, y left, z up), yawed per camera."""
    base = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    a = np.deg2rad(CAM_YAWS[channel])
    yaw = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    t = np.eye(4)
    t[:3, :3] = yaw @ base
    t[:3, 3] = [1.0 * np.cos(a), 1.0 * np.sin(a), 1.5]
    return t


def write_dataroot(root: Path, version: str = "v1.0-mini", images: bool = True) -> Path:
    """The nuScenes tables the report reads (sample_data, sensor, calibrated_sensor, ego_pose, sample,
    sample_annotation, instance, category) for the fake split, and one JPEG per camera and sample."""
    tables = {k: [] for k in ("sample", "sample_data", "sensor", "calibrated_sensor", "ego_pose",
                              "sample_annotation", "instance", "category")}
    h, w = IMAGE_HW
    intrinsic = [[80.0, 0.0, w / 2], [0.0, 80.0, h / 2], [0.0, 0.0, 1.0]]
    for ch in ("LIDAR_TOP",) + CAMERAS:
        t = _cam_to_ego(ch) if ch != "LIDAR_TOP" else np.eye(4)
        tables["sensor"].append({"token": f"sensor_{ch}", "channel": ch, "modality": "lidar" if ch == "LIDAR_TOP" else "camera"})
        tables["calibrated_sensor"].append({"token": f"calib_{ch}", "sensor_token": f"sensor_{ch}",
                                            "translation": t[:3, 3].tolist(), "rotation": matrix_to_quat(t[:3, :3]),
                                            "camera_intrinsic": intrinsic if ch != "LIDAR_TOP" else []})
    for name in DETECTION_CLASSES:
        tables["category"].append({"token": f"cat_{name}", "name": name, "description": ""})
    instances = set()
    for token, s, f in sample_tokens():
        e2g = ego_to_global(s, f)
        ego_yaw = np.arctan2(e2g[1, 0], e2g[0, 0])
        tables["sample"].append({"token": token, "scene_token": f"scene{s}", "timestamp": 1_500_000_000 + s * 100_000_000 + f * 500_000})
        pose = f"pose_{token}"
        tables["ego_pose"].append({"token": pose, "translation": e2g[:3, 3].tolist(),
                                   "rotation": matrix_to_quat(e2g[:3, :3]), "timestamp": 0})
        for ch in ("LIDAR_TOP",) + CAMERAS:
            fname = f"samples/{ch}/{token}.{'pcd.bin' if ch == 'LIDAR_TOP' else 'jpg'}"
            tables["sample_data"].append({"token": f"sd_{ch}_{token}", "sample_token": token, "ego_pose_token": pose,
                                          "calibrated_sensor_token": f"calib_{ch}", "filename": fname,
                                          "is_key_frame": True, "height": h, "width": w})
            if images and ch != "LIDAR_TOP":
                (root / fname).parent.mkdir(parents=True, exist_ok=True)
                cv2.imwrite(str(root / fname), _camera_image(ch, f))
        for i, b in enumerate(gt_boxes(s, f)):
            g = apply_transform(e2g, np.asarray(b["center"])[None])[0]
            tables["sample_annotation"].append({"token": f"ann_{token}_{i}", "sample_token": token,
                                                "instance_token": b["instance"], "translation": g.tolist(),
                                                "size": b["wlh"], "rotation": yaw_to_quat(b["yaw"] + ego_yaw),
                                                "num_lidar_pts": 10, "num_radar_pts": 0})
            if b["instance"] not in instances:
                instances.add(b["instance"])
                tables["instance"].append({"token": b["instance"], "category_token": f"cat_{b['name']}"})
    for name, rows in tables.items():
        _atomic_json(root / version / f"{name}.json", rows)
    return root
