"""Frame streams: image geometry, stream order, DDP sharding, resume, workers, corruption hook, errors."""
from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest
import torch

from conftest import HANDMADE_VERSION, write_handmade
from rctad.config import CAMERAS, DataConfig
from rctad.data.build import load_records
from rctad.data.images import ImageTransform, read_jpeg
from rctad.data.loader import SceneStreamLoader
from rctad.data.streams import plan_epoch, scene_groups
from rctad.errors import UserError
from rctad.geometry import project_to_image

V = HANDMADE_VERSION


@pytest.fixture(scope="module")
def streams_root(tmp_path_factory):
    """Five scenes of different lengths, so streams run out at different steps."""
    root = tmp_path_factory.mktemp("streams")
    write_handmade(root, samples=5, kinds=("straight", "left", "right", "straight", "left"))
    records = load_records(root, V, "hand_all", DataConfig())
    # drop the tail of two scenes to make lengths differ (records stay scene-ordered)
    records = [r for r in records if not (r.scene_name in ("scene-0002", "scene-0004") and r.index_in_scene >= 3)]
    return root, records


@pytest.mark.parametrize("src,dst", [((900, 1600), (128, 352)), ((900, 1600), (256, 704)),
                                     ((900, 1600), (900, 1600)), ((180, 320), (128, 352)), ((90, 160), (64, 100))])
def test_intrinsics_follow_resize_and_crop(tmp_path, src, dst):
    """A bright dot drawn where an ego point projects is found where the adjusted camera projects it."""
    h0, w0 = src
    k = np.array([[1266.0 * w0 / 1600, 0, w0 / 2 + 3.3], [0, 1266.0 * w0 / 1600, h0 / 2 - 7.1], [0, 0, 1]])
    c2e = np.eye(4)
    c2e[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    point = np.array([[12.0, 1.3, 0.4]])
    uv, _ = project_to_image(point, c2e, k)
    img = np.zeros((h0, w0, 3), np.uint8)
    r = max(2.0, w0 / 80)
    yy, xx = np.mgrid[:h0, :w0]
    img[(xx - uv[0, 0]) ** 2 + (yy - uv[0, 1]) ** 2 <= r * r] = 255
    path = tmp_path / "dot.png.jpg"
    cv2.imwrite(str(path), img, [cv2.IMWRITE_JPEG_QUALITY, 100])
    tf = ImageTransform(src, dst)
    out = tf.apply(read_jpeg(path, tf.reduction))
    assert out.shape == (*dst, 3)
    weight = out[..., 1].astype(np.float64)
    weight[weight < 64] = 0
    ys, xs = np.mgrid[:dst[0], :dst[1]]
    found = np.array([(xs * weight).sum(), (ys * weight).sum()]) / weight.sum()
    want, _ = project_to_image(point, c2e, tf.intrinsics(k))
    assert np.abs(found - want[0]).max() < 0.25
    # the same relative position: u' + 0.5 = (u + 0.5) * s (per axis), v' shifted by the crop
    sx, sy = tf.scale()
    np.testing.assert_allclose(want[0], [(uv[0, 0] + 0.5) * sx - 0.5, (uv[0, 1] + 0.5) * sy - 0.5 - tf.top], atol=1e-9)


def test_reduced_decode_is_chosen_when_it_pays():
    assert ImageTransform((900, 1600), (128, 352)).reduction == 4
    assert ImageTransform((900, 1600), (256, 704)).reduction == 2
    assert ImageTransform((900, 1600), (512, 1408)).reduction == 1


def _epoch(loader):
    return [b for b in loader.one_epoch()]


def test_streams_play_whole_scenes_in_order(streams_root):
    root, records = streams_root
    loader = SceneStreamLoader(records, root, (32, 64), 2, seed=3)
    batches = _epoch(loader)
    by_token = {r.token: r for r in records}
    seen = []
    for slot in range(2):
        tokens = [b["sample_token"][slot] for b in batches if b["valid"][slot]]
        firsts = [bool(b["is_first"][slot]) for b in batches if b["valid"][slot]]
        valid = [bool(b["valid"][slot]) for b in batches]
        assert valid == sorted(valid, reverse=True)  # padding only at the end
        for t, first in zip(tokens, firsts):
            assert first == (by_token[t].index_in_scene == 0)
        for a, b in zip(tokens, tokens[1:]):  # consecutive frames of a scene, or a scene change at a first frame
            ra, rb = by_token[a], by_token[b]
            assert (rb.scene_name == ra.scene_name and rb.index_in_scene == ra.index_in_scene + 1) or rb.index_in_scene == 0
        seen += tokens
    assert sorted(seen) == sorted(by_token)  # every frame exactly once per epoch
    assert loader.state_dict()["epoch"] == 1
    again = _epoch(SceneStreamLoader(records, root, (32, 64), 2, seed=3))
    assert [b["sample_token"] for b in again] == [b["sample_token"] for b in batches]
    other = SceneStreamLoader(records, root, (32, 64), 2, seed=3)
    other.epoch = 1
    orders = {tuple(tuple(s) for s in other.plan(e).slots) for e in range(6)}
    assert len(orders) > 1  # reshuffled per epoch


def test_ddp_ranks_take_disjoint_scenes(streams_root):
    _, records = streams_root
    groups = scene_groups(records)
    for world in (1, 2, 3):
        plans = [plan_epoch(groups, 2, 4, seed=1, rank=r, world=world) for r in range(world)]
        assert len({p.steps for p in plans}) == 1  # every rank runs the same number of steps
        scenes = [records[i].scene_name for p in plans for s in p.slots for i in s]
        assert sorted(set(scenes)) == sorted({r.scene_name for r in records})
        per_rank = [{records[i].scene_name for s in p.slots for i in s} for p in plans]
        assert sum(len(s) for s in per_rank) == len(groups)  # disjoint


def test_resume_continues_exactly(streams_root):
    root, records = streams_root
    full = SceneStreamLoader(records, root, (32, 64), 2, seed=5)
    want = [next(full) for _ in range(len(full) + 3)]  # runs into the next epoch
    part = SceneStreamLoader(records, root, (32, 64), 2, seed=5)
    for _ in range(4):
        next(part)
    state = part.state_dict()
    assert (state["epoch"], state["step"]) == (0, 4)
    resumed = SceneStreamLoader(records, root, (32, 64), 2, seed=5)
    resumed.load_state_dict(state)
    got = [next(resumed) for _ in range(len(want) - 4)]
    for a, b in zip(got, want[4:]):
        assert a["sample_token"] == b["sample_token"]
        assert torch.equal(a["images"], b["images"]) and torch.equal(a["is_first"], b["is_first"])


def test_workers_deliver_the_same_batches(streams_root):
    root, records = streams_root
    plain = _epoch(SceneStreamLoader(records, root, (32, 64), 3, seed=2))
    workers = _epoch(SceneStreamLoader(records, root, (32, 64), 3, seed=2, num_workers=2))
    assert len(plain) == len(workers)
    for a, b in zip(plain, workers):
        assert a["sample_token"] == b["sample_token"] and torch.equal(a["images"], b["images"])
        assert torch.equal(a["valid"], b["valid"]) and torch.equal(a["seg"], b["seg"])


class StuckFront:
    """Replaces CAM_FRONT by the stream's previous delivered frame; records what it was given."""

    def __init__(self):
        self.calls = []

    def __call__(self, images, record, frame_index, previous):
        self.calls.append((record.token, frame_index, previous is not None))
        out = list(images)
        if previous is not None:
            out[0] = previous[0]
        else:
            out[0] = np.full_like(images[0], 255)
        return out, [True] + [False] * (len(images) - 1)


@pytest.mark.parametrize("workers", [0, 2])
def test_corruption_hook_sees_the_stream(streams_root, workers):
    root, records = streams_root
    hook = StuckFront()
    batches = _epoch(SceneStreamLoader(records, root, (32, 64), 2, seed=1, corrupt=hook, num_workers=workers))
    white = None
    for b in batches:
        for s in range(2):
            if not b["valid"][s]:
                assert not b["corrupted"][s].any()
                continue
            assert b["corrupted"][s].tolist() == [True] + [False] * 5
            front = b["images"][s, 0]
            if b["is_first"][s]:
                white = front
            assert torch.equal(front, white)  # stuck on the scene's first (white) frame all scene long
    if workers == 0:  # the hook ran in this process: previous is given exactly off scene starts
        assert all(has_prev == (idx > 0) for _, idx, has_prev in hook.calls)


def test_truncated_jpeg_is_a_user_error(tmp_path, handmade_dataroot):
    root = tmp_path / "d"
    shutil.copytree(handmade_dataroot, root, ignore=shutil.ignore_patterns(".rctad_cache"))
    records = load_records(root, V, "hand_val", DataConfig())
    path = root / records[1].cam_paths[2]
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    for workers in (0, 1):
        loader = SceneStreamLoader(records, root, (32, 64), 1, shuffle=False, num_workers=workers)
        with pytest.raises(UserError) as err:
            _epoch(loader)
        assert "truncated" in str(err.value) and "\n" not in str(err.value) and str(path) in str(err.value)
    (root / records[0].cam_paths[0]).unlink()
    with pytest.raises(UserError, match="missing"):
        _epoch(SceneStreamLoader(records, root, (32, 64), 1, shuffle=False))
    garbage = bytes([0xFF, 0xD8]) + b"\x00garbage" * 10 + bytes([0xFF, 0xD9])
    (root / records[0].cam_paths[1]).write_bytes(garbage)
    with pytest.raises(UserError, match="corrupt"):
        read_jpeg(root / records[0].cam_paths[1])


def test_other_image_size_and_batch_contract(tmp_path):
    root = write_handmade(tmp_path / "d", samples=3, image_hw=(120, 200), kinds=("left",), splits={"only": ["scene-0001"]})
    records = load_records(root, V, "only", DataConfig(bev_hw=(32, 32)))
    (b,) = _epoch(SceneStreamLoader(records, root, (48, 96), 3, shuffle=False))[:1]
    assert b["images"].shape == (3, len(CAMERAS), 3, 48, 96) and b["images"].dtype == torch.float32
    assert b["seg"].shape == (3, 6, 32, 32) and b["ego_to_global"].dtype == torch.float64
    assert b["valid"].tolist() == [True, False, False] and b["sample_token"][1] == ""
    t = b["targets"][0]
    assert t["boxes"].shape[1] == 9 and t["map_points"].shape[1:] == (20, 2) and len(t["future_boxes"]) == 6
    assert abs(float(b["images"][0].mean())) < 3.0  # normalised


def test_schedule_adapter_is_deterministic_across_workers(streams_root):
    schedule_mod = pytest.importorskip("rctad.corruptions.schedule")
    from rctad.data.corrupt import ScheduleCorruption
    root, records = streams_root
    schedule = schedule_mod.Schedule.parse("gaussian_noise", "3", "all", "CAM_FRONT", seed=4)
    hook = ScheduleCorruption(schedule, records)
    runs = [_epoch(SceneStreamLoader(records, root, (32, 64), 2, seed=0, corrupt=hook, num_workers=w)) for w in (0, 2)]
    clean = _epoch(SceneStreamLoader(records, root, (32, 64), 2, seed=0))
    for a, b, c in zip(*runs, clean):
        assert torch.equal(a["images"], b["images"]) and torch.equal(a["corrupted"], b["corrupted"])
        for s in range(2):
            if a["valid"][s]:
                assert a["corrupted"][s].tolist() == [True] + [False] * 5
                assert not torch.equal(a["images"][s, 0], c["images"][s, 0])
                assert torch.equal(a["images"][s, 1:], c["images"][s, 1:])


def test_jpeg_damaged_mid_file_with_its_end_marker_intact_is_refused(tmp_path, handmade_dataroot):
    """Scan data overwritten in the middle (start and end markers kept) decodes with OpenCV; the marker
    walk (rctad.data.jpeg_markers) refuses it and names the file. A clean file passes the walk."""
    from rctad.data.jpeg_markers import marker_problem
    records = load_records(handmade_dataroot, V, "hand_val", DataConfig())
    data = np.fromfile(handmade_dataroot / records[0].cam_paths[0], np.uint8)
    assert marker_problem(data) is None
    damaged = data.copy()
    mid = damaged.size // 2
    damaged[mid:mid + 8] = [0x12, 0xFF, 0x3A, 0x55, 0xFF, 0x07, 0x00, 0x9C]   # FF 3A / FF 07: no scan holds them
    assert cv2.imdecode(damaged, cv2.IMREAD_COLOR) is not None   # OpenCV alone would take it
    path = tmp_path / "damaged.jpg"
    damaged.tofile(path)
    with pytest.raises(UserError, match=r"is corrupt \(the scan starting near byte \d+ holds a byte FF"):
        read_jpeg(path)
    assert marker_problem(data[:2]) == "no JPEG start marker"
    after_app0 = 4 + (int(data[4]) << 8 | int(data[5]))   # the first segment after SOI and APP0
    inserted = np.concatenate([data[:after_app0], np.array([0xFF, 0x05], np.uint8), data[after_app0:]])
    assert marker_problem(inserted) == f"marker FF 05 at byte {after_app0} is not a JPEG marker"
