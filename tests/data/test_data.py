"""Records from the devkit tables: frames, labels, futures, commands, map, masks, cache, errors."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from conftest import HANDMADE_VERSION, write_handmade
from rctad.config import COMMANDS, DETECTION_CLASSES, MAP_CLASSES, SEG_CLASSES, DataConfig
from rctad.data import build, cache
from rctad.data.build import load_records
from rctad.data.labels import driving_command
from rctad.data.nusc import open_nuscenes
from rctad.errors import UserError
from rctad.geometry import BevGrid, apply_transform, project_to_image, quat_to_yaw, wrap_angle

V = HANDMADE_VERSION


@pytest.fixture(scope="module")
def hand(handmade_dataroot):
    cfg = DataConfig(cache_dir="")
    return handmade_dataroot, load_records(handmade_dataroot, V, "hand_all", cfg), open_nuscenes(handmade_dataroot, V)


def check_against_devkit(records, nusc):
    """Boxes back in the global frame equal the devkit's; cameras project them as the devkit does."""
    from nuscenes.utils.geometry_utils import view_points
    for rec in records:
        sample = nusc.get("sample", rec.token)
        anns = {nusc.get("sample_annotation", a)["instance_token"]: a for a in sample["anns"]}
        for i, inst in enumerate(rec.boxes.instance):
            box = nusc.get_box(anns[inst])
            centre = apply_transform(rec.ego_to_global, rec.boxes.center[i:i + 1])[0]
            np.testing.assert_allclose(centre, box.center, atol=1e-6)
            np.testing.assert_allclose(rec.boxes.wlh[i], box.wlh, atol=1e-9)
            ego_yaw = np.arctan2(rec.ego_to_global[1, 0], rec.ego_to_global[0, 0])
            assert abs(wrap_angle(rec.boxes.yaw[i] + ego_yaw - box.orientation.yaw_pitch_roll[0])) < 1e-6
            vel = nusc.box_velocity(anns[inst])
            if np.isfinite(vel).all():
                np.testing.assert_allclose(rec.ego_to_global[:3, :3] @ np.r_[rec.boxes.velocity[i], 0.0],
                                           [vel[0], vel[1], 0.0], atol=1e-6)
        for c in (0, 3):  # front and back cameras: our chain vs the devkit's per-camera boxes
            _, boxes, k = nusc.get_sample_data(sample["data"][rec_cam(c)])
            by_inst = {nusc.get("sample_annotation", b.token)["instance_token"]: b for b in boxes}
            for i, inst in enumerate(rec.boxes.instance):
                if inst in by_inst and by_inst[inst].center[2] > 1.0:
                    uv, depth = project_to_image(rec.boxes.center[i:i + 1], rec.cam_to_ego[c], rec.intrinsics[c])
                    np.testing.assert_allclose(uv[0], view_points(by_inst[inst].center[:, None], k, True)[:2, 0], atol=1e-4)


def rec_cam(c):
    from rctad.config import CAMERAS
    return CAMERAS[c]


def test_records_match_devkit(hand):
    root, records, nusc = hand
    assert [r.scene_name for r in records] == sorted(r.scene_name for r in records)
    assert [r.index_in_scene for r in records[:8]] == list(range(8))
    names = {DETECTION_CLASSES[l] for r in records for l in r.boxes.label}
    assert names == {"car", "pedestrian", "traffic_cone"}  # the animal maps to no detection class
    r0 = records[0]
    assert r0.boxes.attribute == ["vehicle.moving", "", "pedestrian.standing"]
    assert list(r0.boxes.num_pts) == [10, 10, 10]
    assert r0.cam_paths[0].startswith("samples/CAM_FRONT/") and r0.image_hw == (90, 160)
    check_against_devkit(records, nusc)


def test_futures_and_masks_at_scene_ends(hand):
    _, records, nusc = hand
    scene = [r for r in records if r.scene_name == "scene-0001"]
    n = len(scene)
    for k, r in enumerate(scene):
        assert list(r.ego_future_mask) == [k + t < n for t in range(1, 7)]
        assert list(r.ego_history_mask) == [k - t >= 0 for t in (3, 2, 1)]
        assert len(r.future_boxes) == 6
        assert [len(b) > 0 for b in r.future_boxes] == [k + t < n for t in range(1, 7)]
        assert np.all(r.ego_future[~r.ego_future_mask] == 0)
    # straight at 5 m/s along x: future ego at 2.5 m per step, history behind
    np.testing.assert_allclose(scene[2].ego_future[:3], [[2.5, 0], [5.0, 0], [7.5, 0]], atol=1e-9)
    np.testing.assert_allclose(scene[2].ego_history[1:], [[-5.0, 0], [-2.5, 0]], atol=1e-9)
    # the pedestrian is annotated at samples 0..3 only: from sample 0 its future has 3 valid steps
    ped = DETECTION_CLASSES.index("pedestrian")
    i = int(np.flatnonzero(scene[0].boxes.label == ped)[0])
    assert list(scene[0].agent_future_mask[i]) == [True] * 3 + [False] * 9
    for t in range(3):  # equal to that instance's box in the later record, moved into this ego frame
        later = scene[t + 1]
        j = later.boxes.instance.index(scene[0].boxes.instance[i])
        g = apply_transform(later.ego_to_global, later.boxes.center[j:j + 1])
        back = apply_transform(np.linalg.inv(scene[0].ego_to_global), g)[0, :2]
        np.testing.assert_allclose(scene[0].agent_future[i, t], back, atol=1e-9)
    car = DETECTION_CLASSES.index("car")
    c = int(np.flatnonzero(scene[0].boxes.label == car)[0])
    assert scene[0].agent_future_mask[c].sum() == n - 1
    np.testing.assert_allclose(scene[0].agent_future[c, 0], [10.0 + 4.0, 3.5], atol=1e-9)


def test_commands_from_trajectories(hand):
    _, records, _ = hand
    first = {r.scene_name: COMMANDS[r.command] for r in records if r.index_in_scene == 0}
    assert first == {"scene-0001": "go_straight", "scene-0002": "turn_left", "scene-0003": "turn_right"}
    mask = np.ones(6, bool)
    fut = np.zeros((6, 2))
    for y, want in ((-2.0, "turn_right"), (-1.99, "go_straight"), (2.0, "turn_left"), (1.99, "go_straight")):
        fut[-1, 1] = y
        assert COMMANDS[driving_command(fut, mask)] == want
    fut[2, 1], fut[-1, 1] = 3.0, 0.0
    assert COMMANDS[driving_command(fut, np.array([1, 1, 1, 0, 0, 0], bool))] == "turn_left"  # last valid step
    assert COMMANDS[driving_command(fut, np.zeros(6, bool))] == "go_straight"


def test_vector_map_polylines(hand):
    _, records, _ = hand
    r = records[0]  # ego at global (20, -1.75), yaw 0: the road spans ego y in [-5.25, 8.75]
    assert set(r.polylines) == set(MAP_CLASSES)
    for lines in r.polylines.values():
        for p in lines:
            assert p.shape == (20, 2) and np.all(np.abs(p[:, 0]) <= 30 + 1e-9) and np.all(np.abs(p[:, 1]) <= 15 + 1e-9)
    div_y = sorted(float(np.mean(p[:, 1])) for p in r.polylines["divider"])
    np.testing.assert_allclose(div_y, [-1.75, 1.75, 5.25], atol=1e-9)
    assert all(np.ptp(p[:, 0]) == pytest.approx(60.0) for p in r.polylines["divider"])
    bound_y = sorted(float(np.mean(p[:, 1])) for p in r.polylines["boundary"])
    np.testing.assert_allclose(bound_y, [-5.25, 8.75], atol=1e-9)  # lanes merge into the road contour
    (pc,) = r.polylines["ped_crossing"]  # the crossing at global x 40..44 is a closed ring
    np.testing.assert_allclose(pc[0], pc[-1], atol=1e-9)
    assert pc[:, 0].min() == pytest.approx(20.0) and pc[:, 0].max() == pytest.approx(24.0)


def test_bev_masks_follow_the_grid(hand):
    _, records, _ = hand
    r = records[0]
    grid = BevGrid(51.2, (50, 50))
    assert r.seg.shape == (len(SEG_CLASSES), 50, 50) and r.seg.dtype == bool
    cy = grid.cell_centers()[0, :, 1]
    road_cols = (cy > -5.25) & (cy < 8.75)
    drivable = r.seg[SEG_CLASSES.index("drivable_area")]
    assert np.array_equal(drivable, np.broadcast_to(road_cols, drivable.shape))
    cx = grid.cell_centers()[:, 0, 0]
    crossing = r.seg[SEG_CLASSES.index("ped_crossing")]
    assert np.array_equal(crossing, ((cx > 20) & (cx < 24))[:, None] & road_cols[None, :])
    car = int(np.flatnonzero(r.boxes.label == DETECTION_CLASSES.index("car"))[0])
    row, col = grid.to_cell(r.boxes.center[car:car + 1, :2])[0].astype(int)
    vehicle = r.seg[SEG_CLASSES.index("vehicle")]
    assert vehicle[row, col] and vehicle.sum() == 2  # 4.5 m long car covers two 2.048 m cells
    ped = r.seg[SEG_CLASSES.index("pedestrian")]
    p = int(np.flatnonzero(r.boxes.label == DETECTION_CLASSES.index("pedestrian"))[0])
    row, col = grid.to_cell(r.boxes.center[p:p + 1, :2])[0].astype(int)
    assert ped[row, col] and ped.sum() == 1
    walk = r.seg[SEG_CLASSES.index("walkway")]
    assert walk[:, road_cols].sum() == 0 and walk.sum() > 0
    divider = r.seg[SEG_CLASSES.index("divider")]
    assert divider.any(axis=0).sum() == 3  # three dividers along x, one column each


def test_cache_hits_and_invalidates(tmp_path, monkeypatch):
    root = write_handmade(tmp_path / "d", samples=4, kinds=("straight", "left"))
    cfg = DataConfig(cache_dir=str(tmp_path / "cache"))
    first = load_records(root, V, "hand_all", cfg)
    calls = []
    real = build.build_records
    monkeypatch.setattr(build, "build_records", lambda *a: calls.append(a) or real(*a))
    again = load_records(root, V, "hand_all", cfg)
    assert calls == [] and [r.token for r in again] == [r.token for r in first]
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a.seg, b.seg)
        np.testing.assert_array_equal(a.agent_future, b.agent_future)
        assert a.boxes.instance == b.boxes.instance and a.polylines.keys() == b.polylines.keys()
        assert all(np.array_equal(x.center, y.center) for x, y in zip(a.future_boxes, b.future_boxes))
    table = root / V / "sample_annotation.json"
    rows = json.loads(table.read_text())
    rows[0]["num_lidar_pts"] = 99
    table.write_text(json.dumps(rows))
    changed = load_records(root, V, "hand_all", cfg)
    assert len(calls) == 1 and changed[0].boxes.num_pts.max() == 99
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 1  # the stale file was replaced
    load_records(root, V, "hand_all", DataConfig(cache_dir=str(tmp_path / "cache"), bev_hw=(20, 20)))
    assert len(calls) == 2  # grid settings are part of the key
    monkeypatch.setattr(cache, "CODE_VERSION", cache.CODE_VERSION + 1)
    load_records(root, V, "hand_all", cfg)
    assert len(calls) == 3


@pytest.mark.parametrize("case", ["no_root", "bad_version", "no_table", "bad_split", "bad_json"])
def test_bad_inputs_are_one_line_user_errors(tmp_path, handmade_dataroot, case):
    root = tmp_path / "d"
    shutil.copytree(handmade_dataroot, root, ignore=shutil.ignore_patterns("samples", ".rctad_cache"))
    version, split = V, "hand_all"
    if case == "no_root":
        root = tmp_path / "nowhere"
    elif case == "bad_version":
        version = "v1.0-trainval"
    elif case == "no_table":
        (root / V / "ego_pose.json").unlink()
    elif case == "bad_split":
        split = "val"
    else:
        (root / V / "sample.json").write_text("{")
    with pytest.raises(UserError) as err:
        load_records(root, version, split, DataConfig(cache_dir=str(tmp_path / "c")))
    msg = str(err.value)
    assert "\n" not in msg and len(msg) < 300
    assert {"no_root": "dataroot", "bad_version": "v1.0-handmade", "no_table": "ego_pose.json",
            "bad_split": "hand_all", "bad_json": "JSON"}[case] in msg


def test_synthetic_set_loads(small_dataroot):
    """The synth writer's output: the same code path, boxes equal the devkit's."""
    splits = json.loads((small_dataroot / "v1.0-mini" / "splits.json").read_text())
    nusc = open_nuscenes(small_dataroot, "v1.0-mini")
    total = 0
    for split, scenes in splits.items():
        records = load_records(small_dataroot, "v1.0-mini", split, DataConfig(bev_hw=(40, 40)))
        assert sorted({r.scene_name for r in records}) == sorted(set(scenes))
        assert records[0].image_hw == (180, 320) and records[0].seg.shape == (6, 40, 40)
        check_against_devkit(records[:4], nusc)
        total += len(records)
    assert total >= 3 * 8


def test_synthetic_variant_runs_unchanged(tmp_path):
    """Another image size, seed and custom splits: the same code path, records, streams and picture."""
    synth = pytest.importorskip("rctad.synth")
    from rctad.data.loader import SceneStreamLoader
    from rctad.data.visualize import render_sample
    root = synth.write_dataset(tmp_path / "v", scenes=2, samples_per_scene=4, image_hw=(96, 176), seed=7,
                               version="v1.0-trainval", workers=1)
    splits = json.loads((root / "v1.0-trainval" / "splits.json").read_text())
    split = sorted(splits)[0]
    records = load_records(root, "v1.0-trainval", split, DataConfig(bev_hw=(24, 24)))
    assert records[0].image_hw == (96, 176)
    check_against_devkit(records, open_nuscenes(root, "v1.0-trainval"))
    batch = next(SceneStreamLoader(records, root, (64, 128), 2, seed=7))
    assert batch["images"].shape[-2:] == (64, 128) and batch["seg"].shape[-2:] == (24, 24)
    png = render_sample(records[1], root, tmp_path / "pic" / "s.png", width=200)
    assert png.stat().st_size > 10_000


def test_show_command(tmp_path, handmade_dataroot):
    import subprocess
    import sys
    from typer.testing import CliRunner
    from rctad.cli.app import app
    from rctad.cli import show
    if not any(c.name == "show" for c in app.registered_commands):
        show.register(app)
    out = tmp_path / "s.png"
    res = CliRunner().invoke(app, ["show", "--dataroot", str(handmade_dataroot), "--version", V,
                                   "--split", "hand_all", "--sample", "3", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert out.stat().st_size > 10_000 and "scene-0001 #3" in res.output
    bad = subprocess.run([sys.executable, "-m", "rctad", "show", "--dataroot", str(handmade_dataroot), "--version", V,
                          "--split", "hand_all", "--sample", "nosuchtoken", "--out", str(out)],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0 and "nosuchtoken" in bad.stderr


def test_shared_tables_hand_back_one_object_until_a_table_changes(tmp_path):
    """rctad.data.nusc.shared_tables: inside the block the same dataroot opens once; a changed table, the
    block's end or another dataroot loads again; nested blocks share the outer one."""
    import os
    from rctad.data.nusc import shared_tables
    root = tmp_path / "hand"
    write_handmade(root)
    other = tmp_path / "other"
    write_handmade(other)
    assert open_nuscenes(root, HANDMADE_VERSION) is not open_nuscenes(root, HANDMADE_VERSION)
    with shared_tables():
        first = open_nuscenes(root, HANDMADE_VERSION)
        with shared_tables():
            assert open_nuscenes(str(root) + "/", HANDMADE_VERSION) is first
        table = root / HANDMADE_VERSION / "sample_annotation.json"
        st = table.stat()
        os.utime(table, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
        changed = open_nuscenes(root, HANDMADE_VERSION)
        assert changed is not first and open_nuscenes(root, HANDMADE_VERSION) is changed
        assert open_nuscenes(other, HANDMADE_VERSION) is not changed
        assert open_nuscenes(root, HANDMADE_VERSION) is not changed          # one object is kept, not two
    assert open_nuscenes(root, HANDMADE_VERSION) is not open_nuscenes(root, HANDMADE_VERSION)
