"""The synthetic nuScenes-format writer: the unmodified devkit loads, maps and scores what it writes."""
from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from rctad.config import CAMERAS, DETECTION_CLASSES, TRACKING_CLASSES
from rctad.errors import UserError
from rctad.geometry import box_corners, invert_transform, project_to_image
from rctad.synth import scene_plan, write_dataset
from rctad.synth.motion import command_of
from rctad.synth.world import LOCATIONS

SMALL = dict(scenes=3, samples_per_scene=8, image_hw=(180, 320), seed=3, version="v1.0-mini", workers=2)
MAP_KEYS = {"node", "line", "polygon", "drivable_area", "road_segment", "road_block", "lane", "ped_crossing",
            "walkway", "stop_line", "carpark_area", "road_divider", "lane_divider", "traffic_light",
            "lane_connector", "arcline_path_3", "connectivity", "version", "canvas_edge"}


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("synth") / "set", **SMALL)


@pytest.fixture(scope="module")
def nusc(small):
    from nuscenes.nuscenes import NuScenes
    return NuScenes(SMALL["version"], str(small), verbose=False)


def test_devkit_loads_every_table_and_file(small, nusc):
    assert len(nusc.scene) == 3 and len(nusc.sample) == 24
    splits = json.loads((small / SMALL["version"] / "splits.json").read_text())
    assert sorted(splits["synth_train"] + splits["synth_val"]) == sorted(s["name"] for s in nusc.scene)
    for sample in nusc.sample:
        assert set(sample["data"]) == set(CAMERAS) | {"LIDAR_TOP"}
        for ch in CAMERAS:
            sd = nusc.get("sample_data", sample["data"][ch])
            assert (sd["height"], sd["width"]) == SMALL["image_hw"] and Path(nusc.get_sample_data_path(sd["token"])).is_file()
    import cv2
    img = cv2.imread(nusc.get_sample_data_path(nusc.sample[0]["data"]["CAM_FRONT"]))
    assert img.shape == (*SMALL["image_hw"], 3)
    # an instance has several annotations, hence a finite velocity; one attribute at most
    ann = nusc.sample_annotation[0]
    assert np.isfinite(nusc.box_velocity(ann["token"])).all()
    assert all(len(a["attribute_tokens"]) <= 1 for a in nusc.sample_annotation)


def test_lidar_counts_match_points_in_boxes(nusc):
    from nuscenes.utils.geometry_utils import points_in_box
    sample = nusc.sample[4]
    path, boxes, _ = nusc.get_sample_data(sample["data"]["LIDAR_TOP"])
    pts = np.fromfile(path, dtype=np.float32).reshape(-1, 5)
    assert len(pts) > 10000
    checked = 0
    for box in boxes:
        ann = nusc.get("sample_annotation", box.token)
        inside = int(points_in_box(box, pts[:, :3].T).sum())
        if ann["num_lidar_pts"] >= 5:
            # points on a box face, in float32, fall either side of it: up to 10 % (2 at least) may test outside
            n_pts = ann["num_lidar_pts"]
            assert n_pts - max(2, 0.1 * n_pts) <= inside <= n_pts, (n_pts, inside)
            checked += 1
    assert checked >= 5


def test_map_expansion_loads_for_every_location(small, nusc):
    from nuscenes.map_expansion.map_api import NuScenesMap
    for loc in LOCATIONS:
        assert set(json.loads((small / "maps" / "expansion" / f"{loc}.json").read_text())) == MAP_KEYS
        nmap = NuScenesMap(str(small), loc)
        x, y = nmap.node[len(nmap.node) // 2]["x"], nmap.node[len(nmap.node) // 2]["y"]
        mask = nmap.get_map_mask((x, y, 100, 100), 0, ["drivable_area", "ped_crossing", "walkway",
                                                        "road_divider", "lane_divider"], (200, 200))
        assert mask.shape == (5, 200, 200) and mask[0].mean() > 0.1 and mask[2].sum() > 0
    for rec in nusc.map:
        assert (small / rec["filename"]).is_file()


def _files(root: Path) -> dict:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != "rctad_synth.json"}


def test_same_seed_same_bytes(tmp_path):
    kw = dict(scenes=2, samples_per_scene=3, image_hw=(90, 160), seed=5)
    a = _files(write_dataset(tmp_path / "a", workers=1, **kw))
    b = _files(write_dataset(tmp_path / "b", workers=2, **kw))
    assert a.keys() == b.keys() and len(a) > 40
    assert all(a[k] == b[k] for k in a)


def test_tables_hold_no_last_bit_noise(small):
    """Every float of the written tables is rounded to TABLE_DECIMALS, so numpy's CPU-dependent last bit
    of sin / cos never reaches the bytes (the same set, and fingerprint, on any machine)."""
    from rctad.synth.writer import TABLE_DECIMALS

    def floats(o):
        if isinstance(o, float):
            yield o
        elif isinstance(o, dict):
            for v in o.values():
                yield from floats(v)
        elif isinstance(o, list):
            for v in o:
                yield from floats(v)
    for table in ("ego_pose", "sample_annotation", "calibrated_sensor"):
        values = list(floats(json.loads((small / SMALL["version"] / f"{table}.json").read_text())))
        assert values and all(v == round(v, TABLE_DECIMALS) for v in values), table
        assert any(v != round(v, TABLE_DECIMALS - 3) for v in values), table   # not rounded coarser


def test_projected_boxes_land_on_their_pixels(small, nusc):
    """Devkit boxes (tables) projected with the devkit's calibration land on the renderer's mask."""
    from rctad.geometry import make_transform, quat_to_yaw
    from rctad.synth.faces import closest_distance
    from rctad.synth.render import SceneRenderer, agent_solids
    from rctad.synth.tables import token
    from rctad.synth.writer import rebuild
    worlds, textures, scenes = rebuild(**{k: SMALL[k] for k in ("scenes", "samples_per_scene", "seed", "version")})
    hits = misses = 0
    for si, scene in enumerate(scenes[:2]):
        r = SceneRenderer(scene, worlds[scene.location], textures[scene.location], SMALL["image_hw"])
        ident = {token(SMALL["seed"], "instance", si, ai): ai + 1 for ai in range(len(scene.agents))}
        for k in (0, 5):
            sample = nusc.get("sample", token(SMALL["seed"], "sample", si, k))
            for c, ch in enumerate(CAMERAS):
                sd = nusc.get("sample_data", sample["data"][ch])
                cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
                ep = nusc.get("ego_pose", sd["ego_pose_token"])
                g2e = invert_transform(make_transform(ep["rotation"], ep["translation"]))
                _, mask = r.render(k, c)
                solids = {sd_.ident: sd_ for sd_ in r.buildings + agent_solids(scene, k)}
                cam_xy = (invert_transform(g2e) @ make_transform(cs["rotation"], cs["translation"]))[:2, 3]
                for ann_tok in sample["anns"]:
                    ann = nusc.get("sample_annotation", ann_tok)
                    centre_e = (g2e[:3, :3] @ np.array(ann["translation"]) + g2e[:3, 3])
                    yaw_e = quat_to_yaw(ann["rotation"]) - quat_to_yaw(ep["rotation"])
                    corners = box_corners(centre_e, ann["size"], yaw_e)
                    cam_to_ego = make_transform(cs["rotation"], cs["translation"])
                    uv, depth = project_to_image(np.vstack([corners, centre_e]), cam_to_ego, cs["camera_intrinsic"])
                    if depth.min() < 1.0:
                        continue
                    me = ident[ann["instance_token"]]
                    own = np.argwhere(mask == me)
                    if len(own):   # every pixel of the object lies inside its projected corners
                        assert own[:, 1].min() >= uv[:8, 0].min() - 2 and own[:, 1].max() <= uv[:8, 0].max() + 2
                        assert own[:, 0].min() >= uv[:8, 1].min() - 2 and own[:, 0].max() <= uv[:8, 1].max() + 2
                    u, v = int(uv[8, 0]), int(uv[8, 1])
                    if not (0 <= u < mask.shape[1] and 0 <= v < mask.shape[0]):
                        continue
                    if mask[v, u] == me:
                        hits += 1
                    else:   # only a nearer object may cover the centre
                        other = int(mask[v, u])
                        assert other != 0, f"{ann['token']} centre pixel shows ground"
                        assert closest_distance(solids[other], cam_xy) < closest_distance(solids[me], cam_xy)
                        misses += 1
    assert hits >= 30, (hits, misses)


@pytest.fixture(scope="module")
def default_scenes():
    from rctad.synth.writer import rebuild
    return rebuild(scenes=10, samples_per_scene=40, seed=0, version="v1.0-mini", textures=False)[2]


def test_all_commands_occur_in_the_default_world(default_scenes):
    cmds = Counter(command_of(s.ego, k) for s in default_scenes for k in range(len(s.ego)))
    assert cmds[0] > 0 and cmds[1] > 0 and cmds[2] > 0, cmds


def test_every_other_category_occurs_in_the_default_world_at_its_rate(default_scenes):
    """Each of the 9 other kinds is placed; per kind the instances stay within the Poisson expectation
    (guaranteed ones + RATES x scenes, +- 4 sigma), and most requested objects find a place."""
    from rctad.synth.classes import OTHER_CLASSES
    from rctad.synth.others import GUARANTEED, RACK_SCENES, RATES
    from rctad.synth.tables import annotated
    n = len(default_scenes)
    placed = Counter(sc.agents[i].cls for sc in default_scenes for i in annotated(sc)
                     if sc.agents[i].cls in OTHER_CLASSES)
    assert set(placed) == set(OTHER_CLASSES), placed
    for cls in OTHER_CLASSES:
        expected = RATES[cls] * n + sum(GUARANTEED[i % len(GUARANTEED)] == cls for i in range(n)) \
            + (cls == "bicycle_rack") * sum(i % RACK_SCENES[0] == RACK_SCENES[1] for i in range(n))
        assert placed[cls] <= expected + 4 * np.sqrt(expected) + 1, (cls, placed[cls], expected)
    assert sum(placed.values()) >= 0.5 * (sum(RATES.values()) * n + n), placed


def test_default_names_are_the_devkit_mini_splits():
    from nuscenes.utils.splits import create_splits_scenes
    plan, splits = scene_plan(10, "v1.0-mini")
    dev = create_splits_scenes()
    assert sorted(n for n, _ in plan) == sorted(dev["mini_train"] + dev["mini_val"])
    assert sorted(splits["synth_val"]) == sorted(dev["mini_val"])


def gt_submission(nusc, split: str, tracking: bool) -> dict:
    """Every GT box of a detection (tracking) class with points in `split`, as a prediction of score 1."""
    from nuscenes.eval.detection.utils import category_to_detection_name
    from nuscenes.utils.splits import get_scenes_of_split
    names = set(get_scenes_of_split(split, nusc))
    results = {}
    for sample in nusc.sample:
        if nusc.get("scene", sample["scene_token"])["name"] not in names:
            continue
        boxes = []
        for tok in sample["anns"]:
            ann = nusc.get("sample_annotation", tok)
            if ann["num_lidar_pts"] + ann["num_radar_pts"] == 0:
                continue   # the devkit drops such GT boxes; predicting them would be false positives
            cat = nusc.get("category", nusc.get("instance", ann["instance_token"])["category_token"])["name"]
            name = category_to_detection_name(cat)
            if name is None:
                continue   # the categories outside the detection classes
            attr = nusc.get("attribute", ann["attribute_tokens"][0])["name"] if ann["attribute_tokens"] else ""
            box = {"sample_token": sample["token"], "translation": ann["translation"], "size": ann["size"],
                   "rotation": ann["rotation"], "velocity": list(nusc.box_velocity(tok)[:2])}
            if tracking:
                if name not in TRACKING_CLASSES:
                    continue
                box.update(tracking_id=ann["instance_token"], tracking_name=name, tracking_score=1.0)
            else:
                box.update(detection_name=name, detection_score=1.0, attribute_name=attr)
            boxes.append(box)
        results[sample["token"]] = boxes
    meta = {"use_camera": True, "use_lidar": False, "use_radar": False, "use_map": False, "use_external": False}
    return {"meta": meta, "results": results}


def test_gt_submission_scores_perfectly(small, nusc, tmp_path):
    from nuscenes.eval.common.config import config_factory
    from nuscenes.eval.detection.evaluate import DetectionEval
    from nuscenes.eval.tracking.evaluate import TrackingEval
    det = tmp_path / "det.json"
    det.write_text(json.dumps(gt_submission(nusc, "synth_val", tracking=False)))
    ev = DetectionEval(nusc, config_factory("detection_cvpr_2019"), str(det), "synth_val", str(tmp_path / "d"),
                       verbose=False)
    metrics, _ = ev.evaluate()
    assert set(metrics.mean_dist_aps) == set(DETECTION_CLASSES)
    assert min(metrics.mean_dist_aps.values()) >= 0.99, metrics.mean_dist_aps
    assert metrics.mean_ap >= 0.99 and metrics.nd_score >= 0.99, (metrics.mean_ap, metrics.nd_score)
    trk = tmp_path / "trk.json"
    trk.write_text(json.dumps(gt_submission(nusc, "synth_val", tracking=True)))
    te = TrackingEval(config_factory("tracking_nips_2019"), str(trk), "synth_val", str(tmp_path / "t"),
                      SMALL["version"], str(small), verbose=False)
    tmetrics, _ = te.evaluate()
    assert tmetrics.compute_metric("amota") >= 0.99


def test_bad_input_and_a_failed_run_leave_nothing(tmp_path, monkeypatch):
    with pytest.raises(UserError):
        write_dataset(tmp_path / "x", scenes=0)
    with pytest.raises(UserError):
        write_dataset(tmp_path / "x", image_hw=(8, 8))
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "f").write_text("x")
    with pytest.raises(UserError):
        write_dataset(tmp_path / "full", scenes=1, samples_per_scene=2)
    from rctad.synth import writer

    def boom(i):
        raise KeyboardInterrupt
    monkeypatch.setattr(writer, "_render_scene", boom)
    with pytest.raises(KeyboardInterrupt):
        write_dataset(tmp_path / "killed", scenes=1, samples_per_scene=2, image_hw=(32, 64), workers=1, seed=3)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["full"]


def test_nobody_drives_through_anybody_in_the_default_world(default_scenes):
    """Over the whole default set: the ego box (the evaluation's) never overlaps any agent's box, and no
    two moving agents overlap (a towed trailer and its truck are one vehicle, 0.8 m apart)."""
    from rctad.synth.collide import footprints, overlaps
    from rctad.synth.ego import ego_rects
    for sc in default_scenes:
        rects = np.stack([footprints(a.poses, a.wlh[:2]) for a in sc.agents])          # (A, T, 4, 2)
        hit = overlaps(rects, ego_rects(sc.ego))
        assert not hit.any(), (sc.name, [sc.agents[i].category for i in np.nonzero(hit.any(1))[0]])
        moving = [i for i, a in enumerate(sc.agents) if np.ptp(a.poses[:, :2], axis=0).max() > 0.5]
        for j, i in enumerate(moving[:-1]):
            others = [o for o in moving[j + 1:] if not _towed_by(sc.agents, o, i)]
            hit = overlaps(rects[others], rects[i]).any(1)
            assert not hit.any(), (sc.name, sc.agents[i].category, sc.agents[i].role)


def _towed_by(agents, trailer: int, truck: int) -> bool:
    """A trailer is written right after the truck towing it, with the truck's speeds."""
    return (trailer == truck + 1 and agents[truck].cls == "truck" and agents[trailer].cls == "trailer"
            and np.array_equal(agents[truck].speed, agents[trailer].speed))


def test_every_event_kind_is_placed_in_the_default_world(default_scenes):
    """Each event kind is placed in the default set, and each split holds events; the ego reacts
    (frames labelled with the event) and some frames stay free driving or turns."""
    from rctad.synth.events import KINDS
    placed = Counter(kind for sc in default_scenes for _, kind, outcome in sc.event_log if outcome == "placed")
    assert set(placed) == set(KINDS), placed
    labels = Counter(ev["event"] for sc in default_scenes for ev in sc.events)
    assert labels["yield"] > 0 and labels["stop-for-lead"] > 0 and labels["obstacle"] + labels["pass"] > 0
    assert labels["cut-in"] > 0 and labels["free"] + labels["turn"] > 0.2 * sum(labels.values()), labels
    plan, splits = scene_plan(10, "v1.0-mini")
    for names in splits.values():
        assert any(ev["event"] not in ("free", "turn") for sc in default_scenes if sc.name in names for ev in sc.events)
