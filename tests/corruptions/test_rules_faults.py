"""The one place a fault is applied to a frame (issue 36): `corruptions.faults.apply_to_frame`.

A fake pixel fault added as one registry row, and a fake timing and a fake calibration fault added as
their functions (here, standing for their module) plus one row each, go through schedules, the
export's delivery target and the stream's record stage with nothing else changed; the severity is
checked once, where the schedule is made, never per image. Needs no conftest (the stream and
`rctad eval` with these rows: tests/corruptions/test_faults_stream.py)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rctad.corruptions import FAMILIES, REGISTRY, TYPES, CorruptionType, apply_schedule, corrupt, faults, registry, resolve
from rctad.corruptions import schedule as schedule_mod
from rctad.corruptions.delivery import ScheduleTarget
from rctad.corruptions.schedule import Schedule, SeverityRule
from rctad.errors import UserError


def xor_pixels(image, mask, rng, previous=None):
    """The fake pixel fault: every value XOR `mask`, on a random half of the rows (drawn from rng)."""
    out = image.copy()
    rows = rng.random(image.shape[0]) < 0.5
    out[rows] ^= np.uint8(mask)
    return out


def first_frame_records(camera, param, seed=None):
    """The fake timing fault: the camera delivers its scene's first key frame."""
    return dataclasses.replace(camera, source=0)


def shift_records(camera, metres, seed):
    """The fake calibration fault: the camera believed `metres` further along its own x, times a draw of seed."""
    delta = np.eye(4)
    delta[0, 3] = metres * (1.0 + np.random.default_rng(seed).random())
    return dataclasses.replace(camera, delta=delta)


def _same(image, param, rng, previous=None):
    return image.copy()


PIXEL_ROW = CorruptionType("fake_xor", "exposure", xor_pixels, (1, 3, 7, 15, 31), "xor mask", "test only")
TIMING_ROW = CorruptionType("fake_first", "alignment", _same, (0,) * 5, "-", "test only", random=False,
                            acts_on="timing", on_records=first_frame_records, note="fake_first: a timing fault")
CALIBRATION_ROW = CorruptionType("fake_shift", "alignment", _same, (0.1, 0.2, 0.3, 0.4, 0.5), "m", "test only",
                                 acts_on="calibration", on_records=shift_records)


@pytest.fixture
def rows():
    for row in (PIXEL_ROW, TIMING_ROW, CALIBRATION_ROW):
        registry.register(row)
    yield
    for row in (PIXEL_ROW, TIMING_ROW, CALIBRATION_ROW):
        registry.unregister(row.name)


def _images(n=6, value=90):
    return [np.random.default_rng(value + c).integers(0, 256, (12, 16, 3), dtype=np.uint8) for c in range(n)]


def test_a_row_is_registered_and_removed_whole(rows):
    assert TYPES["fake_xor"] == "exposure" and "fake_xor" in FAMILIES["exposure"] and "fake_xor" in resolve("all")
    assert FAMILIES["alignment"][-2:] == ("fake_first", "fake_shift")
    with pytest.raises(ValueError, match="taken"):
        registry.register(PIXEL_ROW)
    with pytest.raises(ValueError, match="on_records"):
        CorruptionType("bad", "alignment", _same, (0,) * 5, "-", "-", acts_on="timing")   # a record fault needs its stage
    with pytest.raises(ValueError, match="acts_on"):
        CorruptionType("bad", "sensor", _same, (0,) * 5, "-", "-", acts_on="sound")


def test_rows_are_gone_after_the_fixture():
    assert not {"fake_xor", "fake_first", "fake_shift"} & (set(REGISTRY) | set(TYPES))
    assert all(not n.startswith("fake_") for names in FAMILIES.values() for n in names)


def test_a_pixel_fault_row_is_applied_by_a_schedule(rows):
    sched = Schedule.parse("fake_xor", "4", frames="all", cameras="1,3", seed=5)
    images, previous = _images(), _images(value=7)
    out, flags = apply_schedule(images, sched, "scene-1", 2, 6, previous)
    for cam in range(6):
        if cam in (1, 3):
            rng = np.random.default_rng(sched.pixel_seed("scene-1", 2, cam))
            assert np.array_equal(out[cam], xor_pixels(images[cam], 15, rng)) and flags[cam]
        else:
            assert out[cam] is images[cam] and not flags[cam]
    assert np.array_equal(corrupt(images[0], "fake_xor", 2, seed=3), xor_pixels(images[0], 3, np.random.default_rng(3)))
    # the export's target labels it; a family schedule draws it like any member
    _, flags, applied = ScheduleTarget(sched).deliver(images, "scene-1", 2, 6, previous)
    assert applied == [None, ("fake_xor", "4"), None, ("fake_xor", "4"), None, None]
    family = Schedule.parse("exposure", "3", seed=1)
    assert "fake_xor" in {family.type_for("s", f, c) for f in range(30) for c in range(6)}


def test_a_timing_fault_row_moves_the_source_frame_only(rows):
    sched = Schedule.parse("fake_first", "2", cameras="0,5")
    images = _images()
    out, flags = apply_schedule(images, sched, "s", 3, 6, images)       # the pixel stage leaves it alone
    assert all(o is i for o, i in zip(out, images)) and flags == [False] * 6
    got = faults.record_faults(sched, "s", 3, 6)
    assert [f and (f.type, f.severity, f.source_frame, f.delta) for f in got] == \
        [("fake_first", 2, 0, None), None, None, None, None, ("fake_first", 2, 0, None)]
    assert faults.record_faults(sched, "s", 0, 6) == [None] * 6      # frame 0 delivers frame 0: nothing changed
    target = ScheduleTarget(sched)
    assert sched.record_types() == ["fake_first"] and not target.perturbs_calibration
    out, flags, applied = target.deliver(images, "s", 3, 6, None)
    assert out[0] is images[0] and flags == [True, False, False, False, False, True]
    assert applied[0] == ("fake_first", "2")


def test_a_calibration_fault_row_sets_the_offset_from_its_seed(rows):
    sched = Schedule.parse("fake_shift", "3", cameras="2", seed=4)
    fault = faults.record_faults(sched, "scene-9", 1, 6)[2]
    want = 0.3 * (1.0 + np.random.default_rng(sched.pixel_seed("scene-9", 1, 2)).random())
    assert fault.type == "fake_shift" and fault.source_frame is None and fault.delta[0, 3] == want
    assert ScheduleTarget(sched).perturbs_calibration and sched.acts_on() == {"calibration"}


@dataclasses.dataclass(frozen=True)
class _Record:   # the fields of rctad.data.records.SampleRecord that the record stage reads and writes
    token: str
    scene_name: str
    index_in_scene: int
    cam_paths: tuple
    cam_to_ego: np.ndarray


def test_the_data_layer_reads_a_new_record_fault_without_naming_it(rows):
    from rctad.data.record_faults import apply_record_faults
    records = [_Record(f"t{i}", "s", i, tuple(f"samples/CAM_{c}/{i}.jpg" for c in range(6)), np.tile(np.eye(4), (6, 1, 1)))
               for i in range(4)]
    timing, flags = apply_record_faults(Schedule.parse("fake_first", "1", cameras="4"), records)
    assert [r.cam_paths[4] for r in timing] == ["samples/CAM_4/0.jpg"] * 4
    assert all(list(r.cam_paths[:4]) == list(records[i].cam_paths[:4]) for i, r in enumerate(timing))
    assert flags == {f"t{i}": [False] * 4 + [True, False] for i in (1, 2, 3)}
    shifted, flags = apply_record_faults(Schedule.parse("fake_shift", "5", cameras="1", seed=2), records)
    assert all(list(r.cam_paths) == list(records[i].cam_paths) for i, r in enumerate(shifted))
    assert all(r.cam_to_ego[1][0, 3] > 0.5 and np.array_equal(r.cam_to_ego[0], np.eye(4)) for r in shifted)
    assert set(flags) == {"t0", "t1", "t2", "t3"}


def test_severity_is_checked_once_where_the_schedule_is_made(monkeypatch):
    calls = []
    real = registry.check_severity

    def counting(severity):
        calls.append(severity)
        return real(severity)
    monkeypatch.setattr(registry, "check_severity", counting)
    monkeypatch.setattr(schedule_mod, "check_severity", counting)
    sched = Schedule.parse("all", "ramp:1:5", frames="all", cameras="all", seed=3)
    assert calls == [1, 5]                                   # the ramp's two ends, once
    images = _images()
    delivered = None
    for f in range(8):                                       # 48 images of every kind of type
        delivered, _ = apply_schedule(images, sched, "scene-2", f, 8, delivered)
        ScheduleTarget(sched).deliver(images, "scene-2", f, 8, delivered)
        faults.record_faults(sched, "scene-2", f, 8)
    assert calls == [1, 5]                                   # never again per image
    Schedule.parse("fog", SeverityRule(2))
    assert calls == [1, 5, 2]                                # a typed level: checked when it was made
    for bad in (0, 6, True, 2.0):
        with pytest.raises(UserError, match="severity"):
            SeverityRule(bad)                                # made in code: refused there, not at the first image
    with pytest.raises(UserError, match="severity"):
        SeverityRule(2, 9)
    with pytest.raises(TypeError, match="SeverityRule"):
        Schedule("fog", severity=3)


def test_every_registered_type_declares_one_stage():
    assert {name for name, row in REGISTRY.items() if row.stage == "records"} == {"lag", "extrinsic"}
    assert {REGISTRY["lag"].acts_on, REGISTRY["extrinsic"].acts_on} == {"timing", "calibration"}
    assert all(bool(row.note) == (row.stage == "records") for row in REGISTRY.values())
