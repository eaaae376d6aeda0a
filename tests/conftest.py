"""Shared fixtures: small nuScenes-format datasets written into pytest's tmp dirs.

- `small_dataroot`: `rctad.synth.write_dataset` output, 3 scenes x 8 samples at 180x320, with
  custom splits (`splits.json`); session-scoped, read-only for tests (copy it before changing it).
- `handmade_dataroot`: a tiny hand-written set with exactly known geometry (a straight road along
  global x, a ped crossing, three scenes driving straight / left / right, a car, a pedestrian that
  leaves, a cone and a non-detection category), for assertions that need known values.
  `write_handmade(root, ...)` writes it anywhere (tests that modify tables use their own copy).
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from rctad.config import CAMERAS, parse_sets
from rctad.geometry import matrix_to_quat, yaw_to_quat

# ---- running the suite in parallel (pyproject: `-n auto --dist loadfile`, pytest-xdist) -----------
# Each worker takes whole files (module fixtures are built once), the files that cost the most CPU
# first so that the last file to start is a short one; measured per file, single-threaded, 2026-12-21
# (a file not listed runs after these, in collection order). The order never changes a result.
HEAVY_FILES_FIRST = ("test_workflow.py", "test_train.py", "test_eval_runner.py", "test_images_from.py",
                     "test_demo.py", "test_nuscenes_c_loader.py", "test_synth.py", "test_synth_others.py",
                     "test_gpu_ranks.py", "test_alignment_eval.py", "test_report.py", "test_plan.py", "test_zoo.py",
                     "test_encoder_cache.py", "test_activation_checkpointing.py")


def pytest_xdist_auto_num_workers(config) -> int:
    """`-n auto`: one worker per CPU this process may run on (xdist alone would count physical cores
    where psutil is installed, or every core of the host)."""
    return len(os.sched_getaffinity(0))


def pytest_collection_modifyitems(config, items) -> None:
    rank = {name: i for i, name in enumerate(HEAVY_FILES_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))      # stable: order within a file kept


def _threads_per_worker() -> None:
    """Under xdist, the cores split between the workers: torch and the subprocesses the tests start
    (which read OMP_NUM_THREADS) take their share, instead of every worker using every core."""
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "0"))
    if workers > 0:
        import torch
        share = max(1, len(os.sched_getaffinity(0)) // workers)
        os.environ.setdefault("OMP_NUM_THREADS", str(share))
        torch.set_num_threads(share)


_threads_per_worker()

def built_once(tmp_path_factory, name: str, make) -> Path:
    """`make(folder)` for a session fixture, run by one xdist worker for all of them (the others wait
    on a lock and read what it returned); without xdist, in a fresh temporary folder. The fixtures
    built so are deterministic by seed and read-only for the tests, so sharing them changes nothing."""
    if "PYTEST_XDIST_WORKER" not in os.environ:
        return Path(make(tmp_path_factory.mktemp(name)))
    shared = tmp_path_factory.getbasetemp().parent / f"shared-{name}"
    with open(f"{shared}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        done = shared / ".built"
        if not done.is_file():
            shutil.rmtree(shared, ignore_errors=True)     # a worker that died half-way
            shared.mkdir(parents=True)
            done.write_text(str(make(shared)))
        return Path(done.read_text())


HANDMADE_VERSION = "v1.0-handmade"
LOCATIONS = ("singapore-onenorth", "singapore-hollandvillage", "singapore-queenstown", "boston-seaport")
CAM_YAWS = (0.0, -0.96, -1.92, np.pi, 1.92, 0.96)  # CAMERAS order, radians about ego +z
CAT = {"car": "vehicle.car", "ped": "human.pedestrian.adult", "cone": "movable_object.trafficcone",
       "dog": "animal"}
ATTR = {"car": "vehicle.moving", "ped": "pedestrian.standing"}


def _tok(*parts) -> str:
    return hashlib.md5("/".join(map(str, parts)).encode()).hexdigest()


def cam_rotation(yaw: float) -> np.ndarray:
    """Camera (x right, y down, z forward) -> ego rotation for a camera looking along ego yaw."""
    base = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ base


def ego_state(kind: str, t: float) -> tuple[float, float, float]:
    """Global (x, y, yaw) of the ego at time t (s) for a straight / left / right scene."""
    x0, y0, v = 20.0 + 60.0 * ("straight", "left", "right").index(kind), -1.75, 5.0
    if kind == "straight":
        return x0 + v * t, y0, 0.0
    sign, radius = (1.0 if kind == "left" else -1.0), 12.0
    a = v * t / radius
    return x0 + radius * np.sin(a), y0 + sign * radius * (1 - np.cos(a)), sign * a


def _map_json() -> dict:
    layers = {k: [] for k in ("node", "line", "polygon", "drivable_area", "road_segment", "road_block", "lane",
                              "ped_crossing", "walkway", "stop_line", "carpark_area", "road_divider",
                              "lane_divider", "traffic_light", "lane_connector")}

    def polygon(name, pts):
        nodes = []
        for i, (x, y) in enumerate(pts):
            layers["node"].append({"token": _tok(name, "n", i), "x": float(x), "y": float(y)})
            nodes.append(_tok(name, "n", i))
        layers["polygon"].append({"token": _tok(name, "p"), "exterior_node_tokens": nodes, "holes": []})
        return _tok(name, "p")

    def line(name, pts):
        nodes = []
        for i, (x, y) in enumerate(pts):
            layers["node"].append({"token": _tok(name, "n", i), "x": float(x), "y": float(y)})
            nodes.append(_tok(name, "n", i))
        layers["line"].append({"token": _tok(name, "l"), "node_tokens": nodes})
        return _tok(name, "l")

    def rect(x0, y0, x1, y1):
        return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]

    road = polygon("road", rect(-100, -7, 400, 7))
    layers["drivable_area"].append({"token": _tok("da"), "polygon_tokens": [road]})
    layers["road_segment"].append({"token": _tok("rs"), "polygon_token": road, "is_intersection": False,
                                   "drivable_area_token": _tok("da")})
    for i, (a, b) in enumerate(((-7, -3.5), (-3.5, 0), (0, 3.5), (3.5, 7))):
        layers["lane"].append({"token": _tok("lane", i), "polygon_token": polygon(f"lane{i}", rect(-100, a, 400, b)),
                               "lane_type": "CAR", "from_edge_line_token": "", "to_edge_line_token": "",
                               "left_lane_divider_segments": [], "right_lane_divider_segments": []})
    for i, y in enumerate((-3.5, 3.5)):
        layers["lane_divider"].append({"token": _tok("ld", i), "line_token": line(f"ld{i}", [(-100, y), (400, y)]),
                                       "lane_divider_segments": []})
    layers["road_divider"].append({"token": _tok("rd"), "line_token": line("rd", [(-100, 0), (400, 0)]),
                                   "road_segment_token": _tok("rs")})
    layers["ped_crossing"].append({"token": _tok("pc"), "polygon_token": polygon("pc", rect(40, -7, 44, 7)),
                                   "road_segment_token": _tok("rs")})
    for i, (a, b) in enumerate(((7, 10), (-10, -7))):
        layers["walkway"].append({"token": _tok("ww", i), "polygon_token": polygon(f"ww{i}", rect(-100, a, 400, b))})
    return {**layers, "arcline_path_3": {}, "connectivity": {}, "version": "1.3", "canvas_edge": [500.0, 500.0]}


def _agents(kind: str, k: int, t: float, ex: float) -> list[tuple[str, list, list, float]]:
    """(name, centre, size wlh, yaw) of the agents annotated at sample k of a scene."""
    out = [("car", [ex + 10.0 + 8.0 * t, 1.75, 0.8], [1.9, 4.5, 1.6], 0.0),
           ("cone", [ex + 6.0, -7.5, 0.4], [0.4, 0.4, 0.8], 0.3),
           ("dog", [ex + 3.0, 8.0, 0.3], [0.3, 0.8, 0.6], 0.0)]
    if k < 4:  # the pedestrian leaves after four samples: its futures end there
        out.append(("ped", [ex + 15.0, 8.5 - 0.5 * t, 0.9], [0.6, 0.7, 1.8], -np.pi / 2))
    return out


def write_handmade(root: Path, *, samples: int = 8, image_hw=(90, 160), version: str = HANDMADE_VERSION,
                   kinds=("straight", "left", "right"), splits: dict | None = None) -> Path:
    """Write the hand-made set (module docstring) under `root`; return the dataroot."""
    root = Path(root)
    (root / version).mkdir(parents=True, exist_ok=True)
    (root / "maps" / "expansion").mkdir(parents=True, exist_ok=True)
    h, w = image_hw
    t = {name: [] for name in ("category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor",
                               "ego_pose", "log", "scene", "sample", "sample_data", "sample_annotation", "map")}
    t["category"] = [{"token": _tok("cat", c), "name": c, "description": ""} for c in CAT.values()]
    t["attribute"] = [{"token": _tok("attr", a), "name": a, "description": ""} for a in ATTR.values()]
    t["visibility"] = [{"token": "4", "level": "v80-100", "description": ""}]
    k_cam = np.array([[1266.0 * w / 1600, 0, w / 2], [0, 1266.0 * w / 1600, h / 2], [0, 0, 1]])
    for ch in CAMERAS + ("LIDAR_TOP",):
        t["sensor"].append({"token": _tok("sensor", ch), "channel": ch, "modality": "lidar" if ch == "LIDAR_TOP" else "camera"})
        if ch == "LIDAR_TOP":
            rot, trans, k = np.eye(3), [0.9, 0.0, 1.8], []
        else:
            yaw = CAM_YAWS[CAMERAS.index(ch)]
            rot, trans, k = cam_rotation(yaw), [1.0 * np.cos(yaw) + 1.0, 0.9 * np.sin(yaw), 1.5], k_cam.tolist()
        t["calibrated_sensor"].append({"token": _tok("cs", ch), "sensor_token": _tok("sensor", ch), "translation": trans,
                                       "rotation": matrix_to_quat(rot), "camera_intrinsic": k})
    t["log"] = [{"token": _tok("log"), "logfile": "handmade", "vehicle": "n0", "date_captured": "2026-01-01",
                 "location": LOCATIONS[0]}]
    png = root / "maps" / f"{_tok('png')}.png"
    cv2.imwrite(str(png), np.zeros((50, 50), np.uint8))
    t["map"] = [{"token": _tok("map"), "log_tokens": [_tok("log")], "category": "semantic_prior",
                 "filename": f"maps/{png.name}"}]
    rng = np.random.default_rng(0)
    instances: dict[str, list[str]] = {}
    for si, kind in enumerate(kinds):
        name = f"scene-{si + 1:04d}"
        stoks = [_tok(name, "s", k) for k in range(samples)]
        for k in range(samples):
            ts = 1_600_000_000_000_000 + si * 100_000_000 + k * 500_000
            t["sample"].append({"token": stoks[k], "timestamp": ts, "scene_token": _tok(name),
                                "prev": stoks[k - 1] if k else "", "next": stoks[k + 1] if k + 1 < samples else ""})
            for ci, ch in enumerate(("LIDAR_TOP",) + CAMERAS):
                dt = 0.0 if ch == "LIDAR_TOP" else 0.01 * ci  # cameras fire after the lidar (as in nuScenes)
                ex, ey, eyaw = ego_state(kind, k * 0.5 + dt)
                pose_tok = _tok(name, "pose", k, ch)
                t["ego_pose"].append({"token": pose_tok, "timestamp": ts + int(dt * 1e6),
                                      "rotation": yaw_to_quat(eyaw), "translation": [ex, ey, 0.0]})
                fname = f"samples/{ch}/{name}__{ch}__{ts}." + ("pcd.bin" if ch == "LIDAR_TOP" else "jpg")
                if ch != "LIDAR_TOP":
                    (root / "samples" / ch).mkdir(parents=True, exist_ok=True)
                    img = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
                    cv2.imwrite(str(root / fname), img)
                sd = _tok(name, "sd", k, ch)
                t["sample_data"].append({
                    "token": sd, "sample_token": stoks[k], "ego_pose_token": pose_tok,
                    "calibrated_sensor_token": _tok("cs", ch), "timestamp": ts + int(dt * 1e6),
                    "fileformat": "pcd" if ch == "LIDAR_TOP" else "jpg", "is_key_frame": True,
                    "height": 0 if ch == "LIDAR_TOP" else h, "width": 0 if ch == "LIDAR_TOP" else w, "filename": fname,
                    "prev": _tok(name, "sd", k - 1, ch) if k else "",
                    "next": _tok(name, "sd", k + 1, ch) if k + 1 < samples else ""})
            ex = ego_state(kind, 0.0)[0]
            for agent, centre, size, yaw in _agents(kind, k, k * 0.5, ex):
                inst = _tok(name, "inst", agent)
                instances.setdefault(inst, []).append(_tok(name, "ann", agent, k))
                t["sample_annotation"].append({
                    "token": _tok(name, "ann", agent, k), "sample_token": stoks[k], "instance_token": inst,
                    "visibility_token": "4", "attribute_tokens": [_tok("attr", ATTR[agent])] if agent in ATTR else [],
                    "translation": centre, "size": size, "rotation": yaw_to_quat(yaw),
                    "num_lidar_pts": 10, "num_radar_pts": 0, "prev": "", "next": "", "_agent": agent})
        t["scene"].append({"token": _tok(name), "log_token": _tok("log"), "nbr_samples": samples,
                           "first_sample_token": stoks[0], "last_sample_token": stoks[-1], "name": name,
                           "description": kind})
    by_token = {a["token"]: a for a in t["sample_annotation"]}
    for inst, anns in instances.items():
        for i, a in enumerate(anns):
            by_token[a]["prev"] = anns[i - 1] if i else ""
            by_token[a]["next"] = anns[i + 1] if i + 1 < len(anns) else ""
        agent = by_token[anns[0]].pop("_agent")
        for a in anns[1:]:
            by_token[a].pop("_agent", None)
        t["instance"].append({"token": inst, "category_token": _tok("cat", CAT[agent]), "nbr_annotations": len(anns),
                              "first_annotation_token": anns[0], "last_annotation_token": anns[-1]})
    for name, rows in t.items():
        (root / version / f"{name}.json").write_text(json.dumps(rows))
    for loc in LOCATIONS:
        (root / "maps" / "expansion" / f"{loc}.json").write_text(json.dumps(_map_json()))
    scene_names = [f"scene-{i + 1:04d}" for i in range(len(kinds))]
    splits = splits or {"hand_train": scene_names[:-1], "hand_val": scene_names[-1:], "hand_all": scene_names}
    (root / version / "splits.json").write_text(json.dumps(splits))
    return root


@pytest.fixture(scope="session")
def handmade_dataroot(tmp_path_factory) -> Path:
    return built_once(tmp_path_factory, "handmade", write_handmade)


@pytest.fixture(scope="session")
def small_dataroot(tmp_path_factory) -> Path:
    """3 scenes x 8 samples at 180x320 from `rctad.synth.write_dataset` (custom splits
    synth_train: 2 scenes, synth_val: 1 scene). Read-only for the tests that share it."""
    from rctad.synth import write_dataset
    return built_once(tmp_path_factory, "synth", lambda d: write_dataset(d, scenes=3, samples_per_scene=8, image_hw=(180, 320),
                                                                         seed=0, version="v1.0-mini", workers=1))


# A small, fast variant of the tiny preset for tests that train or evaluate (the real tiny preset is
# what `rctad train` uses).
SMALL_MODEL = ["data.image_hw=64,176", "data.bev_hw=16,16", "model.num_queries=20", "model.num_map_queries=8",
               "model.decoder_layers=1", "model.max_instances=16", "train.warmup_steps=2", "train.log_every=1",
               "train.bn_frames=4", "train.calibration_frames=4"]   # the passes after a stage: 4 frames, not 64 / 48


# A micro variant for the multi-rank tests (tests/train/test_gpu_ranks.py): each rank trains and evaluates
# it on one thread, so its size sets how long those tests take.
MICRO_MODEL = ["data.image_hw=32,96", "data.bev_hw=8,8", "model.embed=32", "model.heads=2", "model.num_queries=8",
               "model.num_map_queries=4", "model.decoder_layers=1", "model.max_instances=8", "model.motion_modes=2",
               "model.plan_modes=2", "train.warmup_steps=1", "train.log_every=1"]


def small_overrides(dataroot: Path, extra=()) -> list[str]:
    return [*SMALL_MODEL, f"data.dataroot={dataroot}", "data.train_split=synth_train", "data.val_split=synth_val", *extra]


@pytest.fixture(scope="session")
def small_checkpoint(small_dataroot, tmp_path_factory) -> Path:
    """A checkpoint of the small model after 2 steps of each stage on `small_dataroot`."""
    from rctad.config import build_config
    from rctad.train.loop import train
    cfg = build_config("tiny", overrides=parse_sets(small_overrides(small_dataroot, ["train.stage1_steps=2", "train.stage2_steps=2"])))
    return built_once(tmp_path_factory, "ckpt", lambda d: train(cfg, d, show_progress=False).final_checkpoint)


EVAL_TASKS = ("detection", "tracking", "segmentation", "mapping", "motion", "planning")   # metrics.json blocks


@pytest.fixture(scope="session")
def small_eval_base(small_checkpoint, small_dataroot, tmp_path_factory):
    """An EvalRequest of `small_checkpoint` on synth_val (replace `out` and the corruption per run)."""
    from rctad.evaluation.request import EvalRequest
    sets = {k: v for k, v in parse_sets(small_overrides(small_dataroot)).items() if k.startswith("data.")}
    return EvalRequest(checkpoint=small_checkpoint, out=tmp_path_factory.mktemp("ev") / "x", overrides=sets,
                       split="synth_val", seed=0)
