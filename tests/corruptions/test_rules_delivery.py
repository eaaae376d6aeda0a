"""The export's delivery targets pinned (issue 21): folder and level names, what `describe` records,
which frames count as corrupted, the per-image generator of a nuScenes-C target (purpose 4, seed, scene
CRC, frame, camera), Camera Crash's cameras, and the flags / applied labels of `deliver` (an image the
corruption leaves as it was is not flagged). Needs no conftest."""
from __future__ import annotations

import zlib

import numpy as np

from rctad.corruptions import faults, nuscenes_c, robobev
from rctad.corruptions.delivery import NuScenesCTarget, ScheduleTarget
from rctad.corruptions.schedule import Schedule


def _images(value: int = 100):
    return [np.full((6, 8, 3), value + c, np.uint8) for c in range(6)]


def test_schedule_target_names_and_description():
    target = ScheduleTarget(Schedule.parse("fog,snow", "ramp:1:3", seed=4))
    assert (target.folder, target.level) == ("fog+snow", "ramp-1-3")
    assert target.describe() == {"kind": "schedule", "type": "fog,snow", "severity": "ramp:1:3", "cameras": "all",
                                 "frames": "all", "seed": 4}
    assert [ScheduleTarget(Schedule.parse(t)).perturbs_calibration for t in ("extrinsic", "alignment", "lag", "fog")] \
        == [True, True, False, False]


def test_schedule_target_counts_a_frame_with_any_camera_chosen():
    one = ScheduleTarget(Schedule.parse("fog", "2", frames="bursts:1:3:1", cameras="5"))
    assert [one.any_corrupted("s", f, 6) for f in range(6)] == [False, True, False, False, True, False]
    none = ScheduleTarget(Schedule.parse("fog", "2", frames="0"))
    assert not any(none.any_corrupted("s", f, 6) for f in range(6))


def test_schedule_target_delivers_flags_and_labels():
    crash = ScheduleTarget(Schedule.parse("camera_crash", "3", cameras="1,4"))
    images = _images()
    out, flags, applied = crash.deliver(images, "s", 0, 2, None)
    assert flags == [False, True, False, False, True, False] and out[0] is images[0] and not out[1].any()
    assert applied == [None, ("camera_crash", "3"), None, None, ("camera_crash", "3"), None]
    black = [np.zeros((6, 8, 3), np.uint8)] * 6
    assert crash.deliver(black, "s", 0, 2, None)[1:] == ([False] * 6, [None] * 6)  # unchanged: not flagged
    lag = ScheduleTarget(Schedule.parse("lag", "2", cameras="0"))
    assert lag.record_faults("s", 3, 6) == faults.record_faults(lag.schedule, "s", 3, 6)
    out, flags, applied = lag.deliver(images, "s", 3, 6, None)
    assert out[0] is images[0] and flags == [True] + [False] * 5 and applied == [("lag", "2")] + [None] * 5
    assert lag.deliver(images, "s", 0, 6, None)[1] == [False] * 6  # frame 0: nothing earlier
    assert ScheduleTarget(Schedule.parse("fog")).record_faults("s", 3, 6) == [None] * 6


def test_nuscenes_c_target_draws_per_image_and_crashes_the_exports_cameras():
    assert NuScenesCTarget("Fog", "mid").seed == 0 and NuScenesCTarget("Fog", "mid").describe()["seed"] == 0
    fog = NuScenesCTarget("Fog", "mid", seed=3)
    assert fog.param == nuscenes_c.get("Fog").param("mid") and fog.crashed is None and fog.any_corrupted("s", 0, 1)
    assert fog.describe() == {"kind": "nuscenes-c", "type": "Fog", "severity": "mid", "robobev_severity": 4,
                              "parameter": fog.param, "seed": 3}
    images = _images()
    out, flags, applied = fog.deliver(images, "scene-2", 5, 9, None)
    for cam in (0, 4):
        rng = np.random.default_rng(np.random.SeedSequence([4, 3, zlib.crc32(b"scene-2"), 5, cam]))
        assert np.array_equal(out[cam], robobev.fog(images[cam], fog.param, rng))
    assert flags == [True] * 6 and applied == [("Fog", "mid")] * 6
    crash = NuScenesCTarget("CameraCrash", "hard", seed=1)
    assert crash.crashed == nuscenes_c.crashed_cameras("CameraCrash", "hard", 1)
    assert crash.describe()["crashed_cameras"] == sorted(crash.crashed) and crash.any_corrupted("s", 0, 1)
    out, flags, applied = crash.deliver(images, "s", 0, 1, None)
    assert flags == [c in crash.crashed for c in range(6)]
    assert all((not out[c].any()) if c in crash.crashed else out[c] is images[c] for c in range(6))
    assert applied == [("CameraCrash", "hard") if c in crash.crashed else None for c in range(6)]
    black = [np.zeros((6, 8, 3), np.uint8)] * 6
    out, flags, applied = crash.deliver(black, "s", 0, 1, None)
    assert flags == [False] * 6 and applied == [None] * 6 and all(o is b for o, b in zip(out, black))
