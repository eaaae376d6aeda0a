"""Alignment faults (lag, extrinsic): the scene-start rule, the pinned magnitudes, the records the
stream reads, the export's links and tables, manifest = schedule, resume after a kill, the sheet."""
import csv
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from rctad.corrupt_export import ExportRequest, run_export
from rctad.corruptions import alignment, apply_schedule, contact_sheet, corrupt, faults
from rctad.corruptions import export_tables
from rctad.corruptions.schedule import Schedule
from rctad.data.build import load_records
from rctad.data.record_faults import apply_record_faults, calibration_from_export
from rctad.geometry import make_transform


@pytest.fixture(scope="module")
def records(small_dataroot):
    return load_records(small_dataroot, "v1.0-mini", "synth_val", use_cache=False)


def _export(root, out, **kw):
    return run_export(ExportRequest(dataroot=str(root), version="v1.0-mini", split="synth_val", out=str(out), **kw))


def _rows(folder):
    with open(folder / "manifest.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_lag_scene_start_rule_and_the_records_it_makes(records):
    schedule = Schedule.parse("lag", "3", cameras="CAM_FRONT")
    sources = [f and f.source_frame for f in (faults.record_faults(schedule, "s", i, 8)[0] for i in range(8))]
    assert sources == [None, 0, 0, 0, 1, 2, 3, 4]   # fewer than k earlier frames: the scene's first; frame 0 is no fault
    assert all(faults.record_faults(schedule, "s", i, 8)[1:] == [None] * 5 for i in range(8))
    lagged, flags = apply_record_faults(schedule, records)
    assert len(records) == 8 and [r.token for r in lagged] == [r.token for r in records]
    for i, (a, b) in enumerate(zip(records, lagged)):
        src = max(0, i - 3)
        assert b.cam_paths[0] == records[src].cam_paths[0] and b.cam_paths[1:] == a.cam_paths[1:]
        assert np.array_equal(a.cam_to_ego, b.cam_to_ego)
        assert flags.get(a.token, [False] * 6) == [i > 0] + [False] * 5
    assert apply_record_faults(Schedule.parse("fog", "3"), records) == (records, {})   # pixel types: untouched


def test_extrinsic_magnitudes_are_pinned_per_severity():
    # 3D_Corruptions_AD spatial_alignment_noise: cr = 2 x (.002 .. .010) per matrix entry, ct = 2 x (.02 .. .10) m
    assert alignment.REFERENCE_CR == pytest.approx((0.004, 0.008, 0.012, 0.016, 0.020))
    assert alignment.SHIFT_SIGMA_M == pytest.approx((0.04, 0.08, 0.12, 0.16, 0.20))
    assert alignment.ROTATION_SIGMA_DEG == pytest.approx((0.1621, 0.3241, 0.4862, 0.6483, 0.8103), abs=1e-4)
    assert alignment.LAG_FRAMES == (1, 2, 3, 4, 5)
    for s in range(1, 6):
        deltas = [alignment.extrinsic_delta(s, np.random.SeedSequence([9, i])) for i in range(3000)]
        rots = np.array([d[:3, :3] for d in deltas])
        assert np.allclose(rots @ rots.transpose(0, 2, 1), np.eye(3), atol=1e-12)          # rigid
        assert np.allclose(np.linalg.det(rots), 1.0)
        w = np.array([[r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]] for r in rots]) / 2  # ~ rotation vector
        t = np.array([d[:3, 3] for d in deltas])
        assert np.degrees(w.std(axis=0)) == pytest.approx([alignment.ROTATION_SIGMA_DEG[s - 1]] * 3, rel=0.06)
        assert t.std(axis=0) == pytest.approx([alignment.SHIFT_SIGMA_M[s - 1]] * 3, rel=0.06)
    one = [alignment.extrinsic_delta(s, np.random.SeedSequence([3])) for s in range(1, 6)]
    assert all(np.allclose(d[:3, 3], s * one[0][:3, 3]) for s, d in zip(range(1, 6), one))   # same draw, scaled


def test_apply_schedule_leaves_alignment_cameras_to_the_records():
    images = [np.full((8, 8, 3), 50 + c, np.uint8) for c in range(6)]
    out, flags = apply_schedule(images, Schedule.parse("alignment", "5"), "s", 3, 8, previous=images)
    assert all(o is i for o, i in zip(out, images)) and flags == [False] * 6


def test_lag_export_links_the_earlier_frame_and_manifest_equals_the_schedule(small_dataroot, records, tmp_path):
    kw = dict(type="lag", severity="2", frames="bursts:3:4", cameras="k:2", seed=4)
    (folder,) = _export(small_dataroot, tmp_path / "c", **kw)
    schedule = Schedule.parse(kw["type"], kw["severity"], kw["frames"], kw["cameras"], kw["seed"])
    lagged, _ = apply_record_faults(schedule, records)
    rows = _rows(folder)
    for i, rec in enumerate(lagged):
        got = faults.record_faults(schedule, rec.scene_name, i, 8)
        mine = rows[6 * i:6 * i + 6]
        assert [r["corrupted"] == "1" for r in mine] == [f is not None for f in got]
        assert [(r["type"], r["severity"]) for r in mine] == [("lag", "2") if f else ("", "") for f in got]
        for cam, r in enumerate(mine):   # every file links to what the in-loader stream reads
            assert Path(os.readlink(folder / r["file"])) == (small_dataroot / rec.cam_paths[cam]).resolve()
    assert 0 < sum(r["corrupted"] == "1" for r in rows) < len(rows)


def test_extrinsic_export_tables_manifest_and_devkit(small_dataroot, records, tmp_path):
    from rctad.data.nusc import open_nuscenes
    kw = dict(type="extrinsic", severity="4", frames="0.5", cameras="CAM_FRONT,CAM_BACK", seed=6)
    (folder,) = _export(small_dataroot, tmp_path / "c", **kw)
    schedule = Schedule.parse(kw["type"], kw["severity"], kw["frames"], kw["cameras"], kw["seed"])
    perturbed, flags = apply_record_faults(schedule, records)
    rows = _rows(folder)
    assert [r["corrupted"] == "1" for r in rows] == [f for r in records for f in flags.get(r.token, [False] * 6)]
    assert {(r["type"], r["severity"]) for r in rows if r["corrupted"] == "1"} == {("extrinsic", "4")}
    assert all(os.path.islink(folder / r["file"]) for r in rows)              # the images stay true: links
    # the folder is a dataroot: the devkit reads the perturbed calibration; the reader gives the loader's matrices
    nusc = open_nuscenes(folder, "v1.0-mini")
    orig = open_nuscenes(small_dataroot, "v1.0-mini")
    for rec, flag in zip(records, (flags.get(r.token, [False] * 6) for r in records)):
        sample = nusc.get("sample", rec.token)
        for cam, name in enumerate(("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_RIGHT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_FRONT_LEFT")):
            sd = nusc.get("sample_data", sample["data"][name])
            cs, cs0 = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"]), \
                orig.get("calibrated_sensor", orig.get("sample_data", sd["token"])["calibrated_sensor_token"])
            assert (cs["token"] != cs0["token"]) == flag[cam]
            delta = np.linalg.inv(make_transform(cs0["rotation"], cs0["translation"])) @ make_transform(cs["rotation"], cs["translation"])
            if flag[cam]:
                want = alignment.extrinsic_delta(4, schedule.pixel_seed(rec.scene_name, rec.index_in_scene, cam))
                assert np.allclose(delta, want, atol=1e-12) and not np.allclose(delta, np.eye(4))
            assert os.path.isfile(folder / sd["filename"])                      # samples/CAM_X/... resolves
    read = calibration_from_export(folder, records)
    for a, b in zip(perturbed, read):
        assert np.allclose(a.cam_to_ego, b.cam_to_ego, atol=1e-12)
        assert np.array_equal(a.cam_to_ego.astype(np.float32), b.cam_to_ego.astype(np.float32))


def test_killed_extrinsic_export_resumes_to_the_same_bytes(small_dataroot, tmp_path, monkeypatch):
    kw = dict(type="alignment", severity="3", frames="bursts:2:3", seed=2)
    (full,) = _export(small_dataroot, tmp_path / "full", **kw)
    real = export_tables.write_tables

    def dying(*args, **kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr(export_tables, "write_tables", dying)
    with pytest.raises(KeyboardInterrupt):
        _export(small_dataroot, tmp_path / "cut", **kw)
    assert not (tmp_path / "cut" / "alignment").exists()
    monkeypatch.setattr(export_tables, "write_tables", real)
    (resumed,) = _export(small_dataroot, tmp_path / "cut", **kw)

    def tree(folder):
        return {str(p.relative_to(folder)): ("link", os.readlink(p)) if p.is_symlink() else ("file", p.read_bytes())
                for p in sorted(folder.rglob("*")) if p.is_symlink() or p.is_file()}
    assert tree(full) == tree(resumed) and "v1.0-mini/calibrated_sensor.json" in tree(full)
    kinds = {r["type"] for r in _rows(full)}
    assert kinds == {"", "lag", "extrinsic"}     # the family draws both members


def test_single_image_views_and_contact_sheet():
    rng = np.random.default_rng(0)
    image, previous = (rng.integers(0, 255, (90, 160, 3), dtype=np.uint8) for _ in range(2))
    assert all(np.array_equal(corrupt(image, "lag", s, previous=previous), previous) for s in range(1, 6))
    assert np.array_equal(corrupt(image, "lag", 3), image)                    # nothing earlier: the image
    yy, xx = np.mgrid[0:90, 0:160]
    smooth = np.repeat((127 + 100 * np.sin(xx / 9.0) * np.cos(yy / 7.0)).astype(np.uint8)[..., None], 3, axis=2)
    moved = [np.abs(corrupt(smooth, "extrinsic", s, seed=1).astype(int) - smooth).mean() for s in range(1, 6)]
    assert all(a < b for a, b in zip(moved, moved[1:])) and moved[0] > 0
    sheet = contact_sheet(image, types="alignment", previous=previous, tile_width=80)
    assert sheet.shape[0] == 26 + 2 * (45 + 4)
    assert math.isclose(alignment.NOMINAL_FOCAL * 1600, 1264, abs_tol=2)
