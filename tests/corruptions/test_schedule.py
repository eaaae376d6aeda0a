"""Corruption schedules: frames, cameras, severity ramps, families, order independence, parsing."""
from __future__ import annotations

import zlib

import numpy as np
import pytest

from rctad.config import CAMERAS
from rctad.corruptions import FAMILIES, NUSCENES_CAMERAS, Schedule, SeverityRule, apply_schedule, corrupt
from rctad.corruptions.schedule import scene_key
from rctad.errors import UserError

N = 400  # frames in the long test stream


def frames_hit(schedule: Schedule, scene: str = "scene-0001", camera: int = 0, n: int = N) -> list[int]:
    return [f for f in range(n) if schedule.decide(scene, f, camera, n) is not None]


def small_images(seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(30, 220, (24, 40, 3), dtype=np.uint8) for _ in range(6)]


def test_camera_order_matches_config():
    assert NUSCENES_CAMERAS == tuple(CAMERAS)
    assert scene_key("scene-0001") == zlib.crc32(b"scene-0001")  # stable across processes, unlike hash()
    assert scene_key("scene-0001") == scene_key("scene-0001") != scene_key("scene-0002")


def test_fraction_selects_exactly_that_share_per_scene():
    s = Schedule.parse("fog", frames="0.3", seed=1)
    hits = frames_hit(s)
    assert len(hits) == 120
    assert hits != frames_hit(s, scene="scene-0002")  # another scene, other frames
    assert hits != frames_hit(Schedule.parse("fog", frames="0.3", seed=2))  # another seed too
    assert all(len(frames_hit(s, camera=c)) == 120 for c in range(6))  # the frame is chosen for all cameras
    assert len(frames_hit(Schedule.parse("fog", frames="0"))) == 0
    assert len(frames_hit(Schedule.parse("fog", frames="all"))) == N


def test_bursts_have_length_l_every_m():
    s = Schedule.parse("motion_blur", frames="bursts:4:10:3")
    hits = set(frames_hit(s))
    assert hits == {f for f in range(N) if (f - 3) % 10 < 4}
    free = Schedule.parse("motion_blur", frames="bursts:4:10")
    phases = set()
    for scene in (f"scene-{i:04d}" for i in range(12)):
        h = frames_hit(free, scene=scene)
        assert len(h) == 160 and all((b - a) in (1, 7) for a, b in zip(h, h[1:]))
        phases.add(h[0] % 10)
    assert len(phases) > 1  # the phase is drawn per scene


def test_camera_subsets_by_name_index_and_random_k():
    by_name = Schedule.parse("patch", cameras="CAM_FRONT,CAM_BACK")
    assert by_name == Schedule.parse("patch", cameras="0,3")
    for f in range(0, N, 7):
        assert [by_name.decide("sc", f, c, N) is not None for c in range(6)] == [True, False, False, True, False, False]
    per_scene = Schedule.parse("patch", cameras="k:2", seed=5)
    chosen = {frozenset(c for c in range(6) if per_scene.decide("sc", f, c, N)) for f in range(N)}
    assert len(chosen) == 1 and len(next(iter(chosen))) == 2  # the same 2 cameras in every frame
    per_frame = Schedule.parse("patch", cameras="k:2:frame", seed=5)
    sets = [frozenset(c for c in range(6) if per_frame.decide("sc", f, c, N)) for f in range(N)]
    assert all(len(x) == 2 for x in sets) and len(set(sets)) > 10
    counts = np.bincount([c for x in sets for c in x], minlength=6)
    assert counts.min() > 0.7 * counts.mean()  # roughly uniform over cameras


def test_severity_fixed_and_ramp():
    assert {Schedule.parse("fog", severity="4").decide("s", f, 0, 50) for f in range(50)} == {4}
    ramp = Schedule.parse("fog", severity="ramp:1:5")
    sev = [ramp.decide("s", f, 0, 41) for f in range(41)]
    assert sev[0] == 1 and sev[-1] == 5 and sev == sorted(sev) and set(sev) == {1, 2, 3, 4, 5}


def test_family_picks_members_deterministically_and_covers_them():
    s = Schedule.parse("blur", seed=3)
    picks = [s.type_for("scene-9", f, c) for f in range(60) for c in range(6)]
    assert set(picks) == set(FAMILIES["blur"])
    assert picks == [s.type_for("scene-9", f, c) for f in range(60) for c in range(6)]
    assert Schedule.parse("fog").type_for("x", 0, 0) == "fog"


def test_apply_schedule_is_independent_of_call_order():
    s = Schedule.parse("noise", frames="0.5", cameras="k:3:frame", severity="ramp:2:5", seed=11)
    frames = {f: small_images(f) for f in range(12)}
    forward = {f: apply_schedule(frames[f], s, "scene-0007", f, 12, None) for f in range(12)}
    for f in reversed(range(12)):  # another worker order gives the same bytes and flags
        imgs, flags = apply_schedule(frames[f], s, "scene-0007", f, 12, None)
        assert flags == forward[f][1]
        assert all(a.tobytes() == b.tobytes() for a, b in zip(imgs, forward[f][0]))
    for f in range(12):
        imgs, flags = forward[f]
        decided = [s.decide("scene-0007", f, c, 12) is not None for c in range(6)]
        assert flags == decided  # noise always changes a selected image
        assert all((im is frames[f][c]) != flags[c] for c, im in enumerate(imgs))


def test_apply_schedule_stuck_repeats_the_delivered_previous_frame():
    s = Schedule.parse("stuck", severity="5", cameras="CAM_FRONT")
    delivered, repeats = None, 0
    for f in range(30):
        imgs = small_images(100 + f)
        out, flags = apply_schedule(imgs, s, "scene-0003", f, 30, delivered)
        if f == 0:
            assert flags == [False] * 6  # nothing to repeat yet
        if flags[0]:
            repeats += 1
            assert out[0].tobytes() == delivered[0].tobytes()
        assert flags[1:] == [False] * 5 and all(o is i for o, i in zip(out[1:], imgs[1:]))
        delivered = out
    assert 15 < repeats < 30  # p = 5/6 per eligible frame


def test_pixels_depend_on_seed_scene_frame_and_camera():
    s = Schedule.parse("gaussian_noise", seed=0)
    img = small_images()
    base = apply_schedule(img, s, "a", 0, 5)[0]
    assert base[0].tobytes() == corrupt(img[0], "gaussian_noise", 3, seed=s.pixel_seed("a", 0, 0)).tobytes()
    others = [apply_schedule(img, s, "b", 0, 5)[0][0], apply_schedule(img, s, "a", 1, 5)[0][0],
              apply_schedule(img, Schedule.parse("gaussian_noise", seed=1), "a", 0, 5)[0][0]]
    assert all(o.tobytes() != base[0].tobytes() for o in others)


@pytest.mark.parametrize("kwargs, match", [
    ({"type": "rain"}, "families: blur"),
    ({"type": "fog", "severity": "7"}, "1, 2, 3, 4, 5"),
    ({"type": "fog", "severity": "ramp:0:5"}, "1, 2, 3, 4, 5"),
    ({"type": "fog", "frames": "1.5"}, "bursts:L:M"),
    ({"type": "fog", "frames": "bursts:12:10"}, "L <= M"),
    ({"type": "fog", "cameras": "CAM_TOP"}, "CAM_FRONT_RIGHT"),
    ({"type": "fog", "cameras": "k:7"}, "N <= 6"),
    ({"type": "fog", "seed": -2}, "seed"),
])
def test_bad_schedule_strings_name_the_valid_forms(kwargs, match):
    with pytest.raises(UserError, match=match):
        Schedule.parse(**kwargs)


def test_describe_round_trips():
    s = Schedule.parse("occlusion", severity="ramp:2:4", frames="bursts:3:8:1", cameras="k:2", seed=4)
    assert Schedule.parse(seed=4, **s.describe()) == s


def test_record_is_the_run_record_and_reads_back():
    s = Schedule.parse("motion_blur", severity="4", frames="bursts:2:5", cameras="CAM_BACK,CAM_FRONT", seed=3)
    record = s.record()
    assert record == {"type": "motion_blur", "severity": 4, "frames": "bursts:2:5", "cameras": "CAM_FRONT,CAM_BACK",
                      "seed": 3}
    assert type(record["severity"]) is int
    assert Schedule.parse(**{**record, "severity": str(record["severity"])}) == s
    assert Schedule.parse("fog", severity="ramp:1:5", cameras="k:2").record()["severity"] == "ramp:1:5"
    assert Schedule.parse("fog", severity=SeverityRule(2)).severity == SeverityRule(2)   # a typed level, as it is
