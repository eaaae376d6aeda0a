"""The categories outside the detection classes (rctad/synth/others.py): the same set written with and
without them differs only by their rows and pixels; the devkit scores GT-as-prediction the same on both;
its bike-rack rule removes the racked bicycles; SparseDrive's all-category obstacles see them."""
from __future__ import annotations

import json
from collections import Counter
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from rctad.config import CAMERAS
from rctad.geometry import box_corners, invert_transform, make_transform, project_to_image, quat_to_yaw
from rctad.synth import write_dataset
from test_synth import gt_submission

KW = dict(scenes=2, samples_per_scene=6, image_hw=(180, 320), seed=3, version="v1.0-mini", workers=2)
OTHER = {"animal", "human.pedestrian.personal_mobility", "human.pedestrian.stroller", "human.pedestrian.wheelchair",
         "movable_object.debris", "movable_object.pushable_pullable", "static_object.bicycle_rack",
         "vehicle.emergency.ambulance", "vehicle.emergency.police"}
UNCHANGED_TABLES = ("ego_pose", "sample", "sample_data", "scene", "category", "attribute", "calibrated_sensor",
                    "log", "map", "sensor", "visibility", "splits")


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    root = tmp_path_factory.mktemp("others")
    return (write_dataset(root / "without", other_categories=False, **KW),
            write_dataset(root / "with", other_categories=True, **KW))


@pytest.fixture(scope="module")
def nuscs(pair):
    from nuscenes.nuscenes import NuScenes
    return tuple(NuScenes(KW["version"], str(r), verbose=False) for r in pair)


def _table(root, name):
    return json.loads((root / KW["version"] / f"{name}.json").read_text())


def _category_of(nusc, ann) -> str:
    return nusc.get("category", nusc.get("instance", ann["instance_token"])["category_token"])["name"]


def test_existing_rows_and_tables_are_byte_identical(pair):
    without, with_ = pair
    for name in UNCHANGED_TABLES:
        assert (without / KW["version"] / f"{name}.json").read_bytes() == \
            (with_ / KW["version"] / f"{name}.json").read_bytes(), name
    for name in ("sample_annotation", "instance"):
        old = [json.dumps(r) for r in _table(without, name)]
        new = {json.dumps(r) for r in _table(with_, name)}
        assert old and all(r in new for r in old), name
        assert len(new) > len(old), name
    cats = {c["token"]: c["name"] for c in _table(with_, "category")}
    old_tokens = {r["token"] for r in _table(without, "instance")}
    added = Counter(cats[r["category_token"]] for r in _table(with_, "instance") if r["token"] not in old_tokens)
    assert set(added) <= OTHER | {"vehicle.bicycle"}, added            # racked bicycles are the only detection class
    assert added["static_object.bicycle_rack"] >= 1 and added["vehicle.bicycle"] >= 2, added


def test_new_objects_follow_the_attribute_rules_and_have_lidar_points(nuscs):
    _, nusc = nuscs
    seen, with_points = Counter(), Counter()
    for ann in nusc.sample_annotation:
        cat = _category_of(nusc, ann)
        if cat not in OTHER:
            continue
        attrs = [nusc.get("attribute", t)["name"] for t in ann["attribute_tokens"]]
        prefix = {"vehicle.emergency.ambulance": "vehicle.", "vehicle.emergency.police": "vehicle.",
                  "human.pedestrian.personal_mobility": "cycle.", "human.pedestrian.stroller": "pedestrian.",
                  "human.pedestrian.wheelchair": "pedestrian."}.get(cat)
        if prefix is None:
            assert attrs == [], (cat, attrs)
        else:
            assert len(attrs) == 1 and attrs[0].startswith(prefix), (cat, attrs)
        assert ann["visibility_token"] in ("1", "2", "3", "4")
        seen[cat] += 1
        with_points[cat] += ann["num_lidar_pts"] > 0
    assert len(seen) >= 4, seen
    assert all(with_points[c] > 0 for c in seen), (seen, with_points)   # the ray caster hits every kind


def test_images_change_only_where_the_new_objects_are(pair, nuscs):
    """Rendered without / with: every changed pixel lies within 2 px of a new object's mask (anti-aliased
    edges), and the projected box of each new category seen at >= 40 % visibility lands on changed
    pixels of the written images."""
    from rctad.synth.render import SceneRenderer
    from rctad.synth.writer import rebuild
    worlds, tex, old = rebuild(KW["scenes"], KW["samples_per_scene"], KW["seed"], KW["version"], other_categories=False)
    _, _, new = rebuild(KW["scenes"], KW["samples_per_scene"], KW["seed"], KW["version"])
    for so, sn in zip(old, new):
        ro = SceneRenderer(so, worlds[so.location], tex[so.location], KW["image_hw"])
        rn = SceneRenderer(sn, worlds[sn.location], tex[sn.location], KW["image_hw"])
        for k in (0, KW["samples_per_scene"] - 1):
            for c in range(len(CAMERAS)):
                (img_o, mask_o), (img_n, mask_n) = ro.render(k, c), rn.render(k, c)
                mine = (mask_n > len(so.agents)).astype(np.uint8)
                near = cv2.dilate(mine, np.ones((5, 5), np.uint8)) > 0
                changed = np.abs(img_o.astype(int) - img_n.astype(int)).max(-1) > 0
                assert not (changed & ~near).any(), (sn.name, k, CAMERAS[c])
                assert np.array_equal(mask_o[~(mine > 0)], mask_n[~(mine > 0)])
    _, nusc = nuscs
    landed = Counter()
    for ann in nusc.sample_annotation:
        cat = _category_of(nusc, ann)
        if cat in OTHER and landed[cat] == 0 and _lands_on_changed_pixels(nusc, ann, pair):
            landed[cat] += 1
    visible = {_category_of(nusc, a) for a in nusc.sample_annotation if a["visibility_token"] >= "2"} & OTHER
    assert len(landed) >= 3 and all(landed[c] > 0 for c in visible), (visible, landed)


def _lands_on_changed_pixels(nusc, ann, pair) -> bool:
    sample = nusc.get("sample", ann["sample_token"])
    for ch in CAMERAS:
        sd = nusc.get("sample_data", sample["data"][ch])
        cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        ep = nusc.get("ego_pose", sd["ego_pose_token"])
        g2e = invert_transform(make_transform(ep["rotation"], ep["translation"]))
        centre = g2e[:3, :3] @ np.array(ann["translation"]) + g2e[:3, 3]
        corners = box_corners(centre, ann["size"], quat_to_yaw(ann["rotation"]) - quat_to_yaw(ep["rotation"]))
        uv, depth = project_to_image(corners, make_transform(cs["rotation"], cs["translation"]), cs["camera_intrinsic"])
        if depth.min() < 1.0:
            continue
        h, w = KW["image_hw"]
        u0, u1 = int(max(uv[:, 0].min(), 0)), int(min(uv[:, 0].max(), w))
        v0, v1 = int(max(uv[:, 1].min(), 0)), int(min(uv[:, 1].max(), h))
        if u1 <= u0 or v1 <= v0:
            continue
        a, b = (cv2.imread(str(r / sd["filename"])) for r in pair)
        if (np.abs(a[v0:v1, u0:u1].astype(int) - b[v0:v1, u0:u1].astype(int)).max(-1) > 12).any():
            return True
    return False


def test_devkit_scores_gt_as_prediction_the_same_with_and_without(pair, nuscs, tmp_path):
    from nuscenes.eval.common.config import config_factory
    from nuscenes.eval.detection.evaluate import DetectionEval
    from nuscenes.eval.tracking.evaluate import TrackingEval
    scores = []
    for i, (root, nusc) in enumerate(zip(pair, nuscs)):
        det = tmp_path / f"det{i}.json"
        det.write_text(json.dumps(gt_submission(nusc, "synth_val", tracking=False)))
        metrics, _ = DetectionEval(nusc, config_factory("detection_cvpr_2019"), str(det), "synth_val",
                                   str(tmp_path / f"d{i}"), verbose=False).evaluate()
        trk = tmp_path / f"trk{i}.json"
        trk.write_text(json.dumps(gt_submission(nusc, "synth_val", tracking=True)))
        tmetrics, _ = TrackingEval(config_factory("tracking_nips_2019"), str(trk), "synth_val",
                                   str(tmp_path / f"t{i}"), KW["version"], str(root), verbose=False).evaluate()
        d, t = metrics.serialize(), tmetrics.serialize()
        d.pop("eval_time"), t.pop("eval_time")
        scores.append((d, t))
    assert scores[0][0]["mean_ap"] >= 0.99 and scores[0][0] == scores[1][0]
    assert scores[0][1] == scores[1][1]


def test_bike_rack_rule_removes_the_racked_bicycles_from_gt_and_predictions(nuscs, tmp_path):
    from nuscenes.eval.common.config import config_factory
    from nuscenes.eval.common.loaders import (add_center_dist, filter_eval_boxes, get_samples_of_custom_split,
                                              load_gt_of_sample_tokens, load_prediction)
    from nuscenes.eval.detection.data_classes import DetectionBox
    from nuscenes.utils.data_classes import Box
    from nuscenes.utils.geometry_utils import points_in_box
    from pyquaternion import Quaternion
    _, nusc = nuscs
    cfg = config_factory("detection_cvpr_2019")
    pred_file = tmp_path / "pred.json"
    pred_file.write_text(json.dumps(gt_submission(nusc, "synth_val", tracking=False)))
    tokens = get_samples_of_custom_split("synth_val", nusc)   # what DetectionEval does for a custom split
    gt = add_center_dist(nusc, load_gt_of_sample_tokens(nusc, tokens, DetectionBox, verbose=False))
    pred, _ = load_prediction(str(pred_file), 500, DetectionBox, verbose=False)
    pred = add_center_dist(nusc, pred)
    for boxes in (gt, pred):
        racked = kept = 0
        for token in boxes.sample_tokens:
            racks = [Box(a["translation"], a["size"], Quaternion(a["rotation"])) for a in
                     (nusc.get("sample_annotation", t) for t in nusc.get("sample", token)["anns"])
                     if a["category_name"] == "static_object.bicycle_rack"]
            for b in boxes[token]:
                if b.ego_dist < cfg.class_range[b.detection_name] and b.num_pts != 0:
                    inside = b.detection_name in ("bicycle", "motorcycle") and any(
                        points_in_box(r, np.array(b.translation)[:, None]).any() for r in racks)
                    racked, kept = racked + inside, kept + (not inside)
        filtered = filter_eval_boxes(nusc, boxes, cfg.class_range)
        assert racked > 0                                             # the rule has something to act on
        assert len(filtered.all) == kept                              # and removes exactly those


def test_sparsedrive_obstacles_see_the_other_categories(nuscs):
    from rctad.evaluation.protocols.scene import scenes_from_nusc
    from rctad.evaluation.protocols.sparsedrive import obstacles
    counts = []
    for nusc in nuscs:
        records = [SimpleNamespace(token=s["token"], scene_token=s["scene_token"]) for s in nusc.sample]
        scenes = scenes_from_nusc(nusc, records)
        n, other = 0, 0
        for scene in scenes.values():
            for ps in scene.samples:
                n += len(obstacles(ps, ps))
                other += sum(a.num_lidar_pts > 0 and a.category in OTHER for a in ps.annotations)
        counts.append((n, other))
    (n_old, other_old), (n_new, other_new) = counts
    assert other_old == 0 and other_new > 0
    assert n_new - n_old >= other_new                                   # plus the racked bicycles with points
