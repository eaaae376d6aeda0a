"""The 13 nuScenes tables of a synthetic set, with every field of the real schema.

One log and one calibrated_sensor per sensor per scene (as in nuScenes), one ego_pose per
sample_data, key frames only (2 Hz). Annotated: every agent that comes within ANNOTATE_RANGE of the
ego during its scene, in every sample of that scene (so each instance has >= 2 annotations and a
finite velocity). num_lidar_pts are the lidar hits counted by the ray caster; num_radar_pts is 0.
"""
from __future__ import annotations

import hashlib

import numpy as np

from rctad.config import CAMERAS
from rctad.geometry import yaw_to_quat
from rctad.synth.agents import Scene
from rctad.synth.classes import ATTRIBUTES, CATEGORIES, VISIBILITY
from rctad.synth.maps import prior_filename
from rctad.synth.rig import cameras, lidar_calibration
from rctad.synth.world import LOCATIONS

ANNOTATE_RANGE = 75.0
SENSORS = tuple(CAMERAS) + ("LIDAR_TOP",)


def token(seed: int, *parts) -> str:
    return hashlib.md5("/".join(str(p) for p in (seed,) + parts).encode()).hexdigest()


def annotated(scene: Scene) -> list[int]:
    """Indices of the scene's agents that get annotations."""
    out = []
    for i, a in enumerate(scene.agents):
        if np.min(np.linalg.norm(a.poses[:, :2] - scene.ego[:, :2], axis=1)) <= ANNOTATE_RANGE:
            out.append(i)
    return out


def log_info(scene: Scene, index: int) -> dict:
    """Log name, vehicle and date in the nuScenes style (n015 Singapore +0800, n008 Boston -0400)."""
    boston = scene.location.startswith("boston")
    vehicle = "n008" if boston else "n015"
    month, day, hour, minute = 7 + index % 3, 1 + (index * 7) % 28, 9 + index % 9, (index * 13) % 60
    zone = "-0400" if boston else "+0800"
    return {"logfile": f"{vehicle}-2018-{month:02d}-{day:02d}-{hour:02d}-{minute:02d}-00{zone}",
            "vehicle": vehicle, "date_captured": f"2018-{month:02d}-{day:02d}"}


def visibility_token(fraction: float) -> str:
    return "1" if fraction < 0.4 else "2" if fraction < 0.6 else "3" if fraction < 0.8 else "4"


def _chain(records: list[dict]) -> None:
    for a, b in zip(records, records[1:]):
        a["next"], b["prev"] = b["token"], a["token"]


def static_tables(seed: int) -> dict:
    return {
        "category": [{"token": token(seed, "category", n), "name": n, "description": f"nuScenes category {n}.",
                      "index": i} for n, i in CATEGORIES],
        "attribute": [{"token": token(seed, "attribute", n), "name": n, "description": d} for n, d in ATTRIBUTES],
        "visibility": [{"token": t, "level": lv, "description": d} for t, lv, d in VISIBILITY],
        "sensor": [{"token": token(seed, "sensor", ch), "channel": ch,
                    "modality": "lidar" if ch == "LIDAR_TOP" else "camera"} for ch in SENSORS],
    }


def build_tables(scenes: list[Scene], results: list[dict], seed: int, image_hw: tuple[int, int],
                 base_timestamps: list[int]) -> dict:
    """All 13 tables; results[i] holds `counts` (T, A) lidar hits and `visibility` (T, A) per agent."""
    t = static_tables(seed)
    t.update({k: [] for k in ("calibrated_sensor", "ego_pose", "log", "scene", "sample", "sample_data",
                              "instance", "sample_annotation")})
    cat_tok = {r["name"]: r["token"] for r in t["category"]}
    attr_tok = {r["name"]: r["token"] for r in t["attribute"]}
    logs_by_location = {loc: [] for loc in LOCATIONS}
    cams = cameras(image_hw)
    lidar_t, lidar_q = lidar_calibration()
    for si, (scene, res, ts0) in enumerate(zip(scenes, results, base_timestamps)):
        info = log_info(scene, si)
        log = token(seed, "log", si)
        logs_by_location[scene.location].append(log)
        t["log"].append({"token": log, "logfile": info["logfile"], "vehicle": info["vehicle"],
                         "date_captured": info["date_captured"], "location": scene.location})
        calib = {}
        for cam in cams:
            calib[cam.channel] = token(seed, "calib", si, cam.channel)
            t["calibrated_sensor"].append({"token": calib[cam.channel], "sensor_token": token(seed, "sensor", cam.channel),
                                           "translation": list(cam.translation), "rotation": list(cam.rotation),
                                           "camera_intrinsic": cam.intrinsic.tolist()})
        calib["LIDAR_TOP"] = token(seed, "calib", si, "LIDAR_TOP")
        t["calibrated_sensor"].append({"token": calib["LIDAR_TOP"], "sensor_token": token(seed, "sensor", "LIDAR_TOP"),
                                       "translation": list(lidar_t), "rotation": list(lidar_q), "camera_intrinsic": []})
        n = len(scene.ego)
        samples = [{"token": token(seed, "sample", si, k), "timestamp": ts0 + k * 500000, "prev": "", "next": "",
                    "scene_token": token(seed, "scene", si)} for k in range(n)]
        _chain(samples)
        t["sample"] += samples
        t["scene"].append({"token": token(seed, "scene", si), "log_token": log, "nbr_samples": n,
                           "first_sample_token": samples[0]["token"], "last_sample_token": samples[-1]["token"],
                           "name": scene.name, "description": scene_description(scene)})
        for ch in SENSORS:
            chain = []
            for k, smp in enumerate(samples):
                sd = token(seed, "sample_data", si, ch, k)
                ep = token(seed, "ego_pose", si, ch, k)
                x, y, yaw = scene.ego[k]
                t["ego_pose"].append({"token": ep, "timestamp": smp["timestamp"], "rotation": yaw_to_quat(float(yaw)),
                                      "translation": [float(x), float(y), 0.0]})
                is_cam = ch != "LIDAR_TOP"
                chain.append({"token": sd, "sample_token": smp["token"], "ego_pose_token": ep,
                              "calibrated_sensor_token": calib[ch], "timestamp": smp["timestamp"],
                              "fileformat": "jpg" if is_cam else "pcd", "is_key_frame": True,
                              "height": image_hw[0] if is_cam else 0, "width": image_hw[1] if is_cam else 0,
                              "filename": data_filename(info["logfile"], ch, smp["timestamp"]), "prev": "", "next": ""})
            _chain(chain)
            t["sample_data"] += chain
        _annotations(t, scene, si, res, samples, seed, cat_tok, attr_tok)
    t["map"] = [{"token": token(seed, "map", loc), "log_tokens": logs_by_location[loc], "category": "semantic_prior",
                 "filename": prior_filename(loc, seed)} for loc in LOCATIONS]
    return t


def _annotations(t, scene, si, res, samples, seed, cat_tok, attr_tok) -> None:
    for ai in annotated(scene):
        a = scene.agents[ai]
        inst = token(seed, "instance", si, ai)
        attrs = a.attributes()
        anns = []
        for k, smp in enumerate(samples):
            x, y, yaw = a.poses[k]
            anns.append({"token": token(seed, "ann", si, ai, k), "sample_token": smp["token"], "instance_token": inst,
                         "visibility_token": visibility_token(float(res["visibility"][k, ai])),
                         "attribute_tokens": [attr_tok[attrs[k]]] if attrs[k] else [],
                         "translation": [float(x), float(y), a.wlh[2] / 2], "size": [float(v) for v in a.wlh],
                         "rotation": yaw_to_quat(float(yaw)), "prev": "", "next": "",
                         "num_lidar_pts": int(res["counts"][k, ai]), "num_radar_pts": 0})
        _chain(anns)
        t["sample_annotation"] += anns
        t["instance"].append({"token": inst, "category_token": cat_tok[a.category], "nbr_annotations": len(anns),
                              "first_annotation_token": anns[0]["token"], "last_annotation_token": anns[-1]["token"]})


def data_filename(logfile: str, channel: str, timestamp: int) -> str:
    ext = "pcd.bin" if channel == "LIDAR_TOP" else "jpg"
    return f"samples/{channel}/{logfile}__{channel}__{timestamp}.{ext}"


def scene_description(scene: Scene) -> str:
    from collections import Counter
    n = Counter(a.cls for a in scene.agents)
    return (f"Synthetic drive in {scene.location}, intersections and a curved ring road; "
            f"{n['car']} cars, {n['pedestrian']} pedestrians, parked vehicles, construction zone")
