"""The corruption rules pinned (issue 21): the severity tables against their documented values
(../shared/notes/corruptions.md for ImageNet-C's, the family modules' docstrings for ours), the
schedule's boundaries (fraction rounding half up, burst windows, ramps, camera counts), the burst phase
and the family member draws for coverage (every value reachable, none outside), the fault
probabilities as frequencies, and corrupt() deterministic by seed for any shape (hypothesis).
Needs no conftest (benchmarks/mutation.py runs it with --noconftest)."""
from __future__ import annotations

import zlib
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rctad.corruptions import corrupt
from rctad.corruptions.registry import FAMILIES, REGISTRY, parameter_rows
from rctad.corruptions.schedule import CameraRule, FrameRule, Schedule, SeverityRule, apply_schedule, scene_key
from rctad.corruptions.sensor import FAULT_PROBABILITY
from rctad.errors import UserError

DOCUMENTED = {  # severity 1 -> 5
    "gaussian_noise": (.08, .12, .18, .26, .38), "shot_noise": (60, 25, 12, 5, 3),
    "impulse_noise": (.03, .06, .09, .17, .27), "gaussian_blur": (1, 2, 3, 4, 6),
    "defocus_blur": ((3, .1), (4, .5), (6, .5), (8, .5), (10, .5)),
    "brightness": (.1, .2, .3, .4, .5), "contrast": (.4, .3, .2, .1, .05),
    "low_light": (.5, .4, .35, .3, .2),  # exposure.py: nuScenes-C's .4/.3/.2 at 2/4/5, .5/.35 at 1/3
    "color_quant": (32, 16, 11, 8, 4),  # weather.py
    "frame_lost": (1 / 6, 2 / 6, 3 / 6, 4 / 6, 5 / 6), "stuck": (1 / 6, 2 / 6, 3 / 6, 4 / 6, 5 / 6),
}


@pytest.mark.parametrize("name", sorted(DOCUMENTED))
def test_severity_table_is_the_documented_one(name):
    assert np.ravel(REGISTRY[name].params).tolist() == pytest.approx(np.ravel(DOCUMENTED[name]).tolist())
    assert FAULT_PROBABILITY == pytest.approx(tuple(k / 6 for k in range(1, 6)))


def test_scene_key_is_crc32():
    assert scene_key("scene-0001") == zlib.crc32(b"scene-0001") and scene_key("é") == zlib.crc32("é".encode())


def test_fraction_rounds_half_up_exactly():
    for p, n, want in [(0.25, 10, 3), (0.24, 10, 2), (0.0, 7, 0), (1.0, 7, 7), (0.5, 5, 3), (0.3, 10, 3)]:
        rule = FrameRule.parse(str(p))
        for seed in (0, 1):
            assert sum(rule.selects(seed, "s", f, n) for f in range(n)) == want


def test_fraction_parse_bounds():
    assert FrameRule.parse("0").fraction == 0.0 and FrameRule.parse("1").fraction == 1.0
    for bad in ("-0.01", "1.01", "x", "bursts:1", "bursts:1:2:3:4", "bursts:3:2", "bursts:0:2", "bursts:1:2:-1"):
        with pytest.raises(UserError):
            FrameRule.parse(bad)
    assert str(FrameRule.parse("bursts:2:2:0")) == "bursts:2:2:0" and str(FrameRule.parse("bursts:1:1")) == "bursts:1:1"


def test_burst_window_with_fixed_phase():
    rule = FrameRule.parse("bursts:2:5:3")
    assert [rule.selects(0, "s", f, 12) for f in range(12)] == \
        [False, False, False, True, True, False, False, False, True, True, False, False]  # (f - 3) % 5 < 2


def test_burst_phase_covers_its_range():
    rule = FrameRule.parse("bursts:1:4")
    phases = Counter()
    for k in range(120):
        sel = [f for f in range(4) if rule.selects(7, f"scene-{k}", f, 8)]
        assert len(sel) == 1  # exactly one frame of each period
        phases[sel[0]] += 1
    assert set(phases) == {0, 1, 2, 3} and min(phases.values()) >= 15  # uniform-ish over [0, 4)


def test_ramp_values_and_rounding():
    assert [SeverityRule.parse("ramp:1:5").at(f, 5) for f in range(5)] == [1, 2, 3, 4, 5]
    assert [SeverityRule.parse("ramp:1:2").at(f, 3) for f in range(3)] == [1, 2, 2]  # 1.5 rounds up
    assert [SeverityRule.parse("ramp:5:1").at(f, 3) for f in range(3)] == [5, 3, 1]
    assert SeverityRule.parse("ramp:2:4").at(0, 1) == 2 and SeverityRule.parse(" 4 ").at(3, 9) == 4
    assert str(SeverityRule.parse("ramp:2:4")) == "ramp:2:4" and str(SeverityRule()) == "3"
    for bad in ("ramp:1", "ramp:0:3", "ramp:1:6", "6", "0", "x", "ramp:a:2"):
        with pytest.raises(UserError):
            SeverityRule.parse(bad)


def test_camera_rules():
    assert CameraRule.parse("CAM_BACK, 0").indices == (0, 3)
    with pytest.raises(UserError, match="named twice"):          # a camera named twice is refused (issue 37)
        CameraRule.parse("CAM_BACK,0, 0")
    assert CameraRule.parse("5").indices == (5,)
    for bad in ("6", "CAM_X", "k:0", "k:7", "k:2:x", "k:1:frame:1", "-1"):
        with pytest.raises(UserError):
            CameraRule.parse(bad)
    assert CameraRule.parse("k:6").k == 6 and CameraRule.parse("k:1:frame").per_frame
    assert str(CameraRule.parse("k:2:frame")) == "k:2:frame" and str(CameraRule.parse("k:2")) == "k:2"
    assert str(CameraRule.parse("3,1")) == "1,3" and str(CameraRule()) == "all"
    scene = CameraRule.parse("k:2")
    assert len({scene.chosen(0, "s", f, 6) for f in range(6)}) == 1 and len(scene.chosen(0, "s", 0, 6)) == 2
    frame = CameraRule.parse("k:2:frame")
    picks = [frame.chosen(0, "s", f, 6) for f in range(40)]
    assert all(len(p) == 2 for p in picks) and len(set(picks)) > 5
    assert set().union(*picks) == set(range(6))
    assert CameraRule().chosen(0, "s", 0, 6) == frozenset(range(6))


def test_schedule_decide_boundaries_and_seed():
    sched = Schedule.parse("fog", "ramp:1:3", "all", "0", seed=0)
    assert [sched.decide("s", f, 0, 3) for f in range(3)] == [1, 2, 3]
    assert sched.decide("s", 0, 1, 3) is None
    for f in (-1, 3):
        with pytest.raises(ValueError):
            sched.decide("s", f, 0, 3)
    for bad in (-1, True, 1.5):
        with pytest.raises(UserError):
            Schedule("fog", seed=bad)
    assert Schedule("fog", seed=0).seed == 0 and Schedule("fog", seed=np.int64(3)).seed == 3
    assert sched.describe() == {"type": "fog", "severity": "ramp:1:3", "cameras": "0", "frames": "all"}
    assert Schedule.parse("fog", frames="0.5").describe()["frames"] == "0.5"


def test_family_member_draw_covers_the_family():
    sched = Schedule.parse("noise")
    got = Counter(sched.type_for("s", f, c) for f in range(20) for c in range(6))
    assert set(got) == set(FAMILIES["noise"]) and min(got.values()) >= 20
    assert Schedule.parse("fog").type_for("s", 0, 0) == "fog"


@pytest.mark.parametrize("name", ["frame_lost", "stuck"])
def test_fault_probabilities_as_frequencies(name):
    image, previous = np.full((2, 2, 3), 200, np.uint8), np.full((2, 2, 3), 9, np.uint8)
    hits = np.array([[not np.array_equal(corrupt(image, name, s, seed=k, previous=previous), image)
                      for s in range(1, 6)] for k in range(600)])  # (seeds, severities)
    assert np.abs(hits.mean(axis=0) - np.arange(1, 6) / 6).max() < 0.06  # 3.5 sigma at n = 600
    assert (hits[:, :-1] <= hits[:, 1:]).all()  # lost at s -> lost at every higher severity
    assert np.array_equal(corrupt(image, "stuck", 5, seed=0), image)  # nothing to repeat


def test_apply_schedule_flags_and_checks():
    images = [np.full((4, 4, 3), 100 + c, np.uint8) for c in range(6)]
    sched = Schedule.parse("camera_crash", "3", "all", "1,4")
    out, flags = apply_schedule(images, sched, "s", 0, 2)
    assert flags == [False, True, False, False, True, False]
    assert out[0] is images[0] and not out[1].any() and not out[4].any()
    black = [np.zeros((4, 4, 3), np.uint8)] * 6
    assert apply_schedule(black, sched, "s", 0, 2)[1] == [False] * 6  # unchanged -> not corrupted
    with pytest.raises(ValueError):
        apply_schedule(images[:5], sched, "s", 0, 2)
    with pytest.raises(ValueError):
        apply_schedule(images, sched, "s", 0, 2, previous=images[:5])
    stuck = Schedule.parse("stuck", "5", "all", "all", seed=0)
    prev = [np.zeros((4, 4, 3), np.uint8)] * 6
    out, flags = apply_schedule(images, stuck, "s", 1, 2, previous=prev)
    assert all(np.array_equal(o, prev[0]) == f for o, f in zip(out, flags)) and any(flags)


@settings(max_examples=30, deadline=None, derandomize=True)
@given(h=st.integers(1, 9), w=st.integers(1, 9), name=st.sampled_from(sorted(REGISTRY)),
       severity=st.integers(1, 5), seed=st.integers(0, 2**32))
def test_corrupt_is_deterministic_by_seed_for_any_shape(h, w, name, severity, seed):
    image = np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)
    previous = np.zeros_like(image)
    a = corrupt(image, name, severity, seed=seed, previous=previous)
    assert a.shape == image.shape and a.dtype == np.uint8
    assert np.array_equal(a, corrupt(image.copy(), name, severity, seed=seed, previous=previous.copy()))


def test_every_severity_table_equals_docs_corruptions_md():
    text = (Path(__file__).resolve().parents[2] / "docs" / "corruptions.md").read_text()
    documented = {}
    for row in text.splitlines():
        cells = [c.strip() for c in row.strip().strip("|").split("|")]
        if len(cells) == 8 and cells[0] not in ("type", "---"):
            documented[cells[0]] = (cells[1], cells[2], cells[3:])
    shipped = {name: (fam, unit, params) for name, fam, unit, params, _ in parameter_rows()}
    assert sorted(shipped) == sorted(documented), "docs/corruptions.md needs one row per registered type"
    for name, row in shipped.items():
        assert row == documented[name], f"{name}: the registry's table differs from docs/corruptions.md"


def test_rule_defaults_and_frozen_schedule():
    import dataclasses
    assert FrameRule("fraction").fraction == 1.0 and all(FrameRule("fraction").selects(0, "s", f, 4) for f in range(4))
    scene_wise = CameraRule("random", k=2)  # constructed in code: per scene unless per_frame is asked for
    assert not scene_wise.per_frame and len({scene_wise.chosen(0, "s", f, 6) for f in range(8)}) == 1
    sched = Schedule("fog")
    with pytest.raises(dataclasses.FrozenInstanceError):
        sched.seed = 1
    assert hash(sched) == hash(Schedule("fog"))


def test_random_stream_purposes_are_pinned():
    # every draw of a schedule is keyed by its purpose: changing one changes every exported schedule's
    # frames, cameras, members or pixels for the same seed (no corrupted set made before would reproduce)
    from rctad.corruptions import schedule as S
    assert (S._FRAMES, S._CAMERAS, S._TYPE, S._PIXELS) == (1, 2, 3, 4)
    seq = Schedule("fog", seed=7).pixel_seed("scene-1", 2, 3)
    assert seq.entropy == [4, 7, zlib.crc32(b"scene-1"), 2, 3]


def test_stuck_refuses_a_previous_frame_of_another_size_or_dtype():
    from rctad.corruptions import sensor
    image = np.full((2, 2, 3), 200, np.uint8)
    with pytest.raises(UserError, match="previous frame"):
        corrupt(image, "stuck", 5, seed=0, previous=np.zeros((2, 3, 3), np.uint8))  # another size
    with pytest.raises(UserError, match="previous frame"):
        sensor.stuck(image, 1.0, np.random.default_rng(0), np.zeros((2, 2, 3), np.float32))  # another dtype
    assert np.array_equal(sensor.stuck(image, 1.0, np.random.default_rng(0), image * 0), image * 0)  # p = 1
    assert np.array_equal(sensor.stuck(image, 0.0, np.random.default_rng(0), image * 0), image)  # p = 0
    assert np.array_equal(sensor.frame_lost(image, 1.0, np.random.default_rng(0)), image * 0)
    assert np.array_equal(sensor.frame_lost(image, 0.0, np.random.default_rng(0)), image)


def test_registry_names_families_and_listing():
    from rctad.corruptions.registry import TYPES, resolve
    assert list(FAMILIES) == ["blur", "occlusion", "exposure", "noise", "sensor", "weather", "alignment"]
    assert FAMILIES["sensor"] == ("camera_crash", "frame_lost", "stuck") and TYPES["fog"] == "weather"
    assert list(REGISTRY) == [n for fam in FAMILIES.values() for n in fam]  # in family order
    assert resolve("stuck") == ["stuck"] and resolve("all") == list(TYPES)
    assert resolve("fog, weather,blur ,fog") == ["fog", "color_quant", "snow", "gaussian_blur", "motion_blur",
                                                 "defocus_blur"]  # in order, each once
    with pytest.raises(UserError, match="unknown corruption 'fgo'"):
        resolve("fog,fgo")
    rows = {r[0]: r for r in parameter_rows()}
    assert rows["defocus_blur"][3][:2] == ["3/0.1", "4/0.5"]  # a tuple joined by "/", floats as %.3g
    assert rows["frame_lost"][3][0] == "0.167" and rows["shot_noise"][3] == ["60", "25", "12", "5", "3"]
    assert rows["camera_crash"][1:3] == ("sensor", "(levels = cameras in a schedule)")


def test_corrupt_checks_severity_name_and_seed():
    from rctad.corruptions.registry import check_severity, get
    image = np.full((2, 2, 3), 200, np.uint8)
    assert [check_severity(s) for s in (1, 5, np.int64(3))] == [1, 5, 3]
    for bad in (0, 6, True, np.bool_(True), 3.0, "3"):
        with pytest.raises(UserError, match="severity"):
            check_severity(bad)
    with pytest.raises(UserError, match="unknown corruption type 'blur'"):
        get("blur")  # a family is not a type
    for bad in (-1, True, 1.5):
        with pytest.raises(UserError, match="seed must be a non-negative integer"):
            corrupt(image, "gaussian_noise", 1, seed=bad)
    by_seq = corrupt(image, "gaussian_noise", 3, seed=np.random.SeedSequence(7))
    assert np.array_equal(by_seq, corrupt(image, "gaussian_noise", 3, seed=np.random.SeedSequence(7)))
    assert np.array_equal(corrupt(image, "gaussian_noise", 3, seed=0), corrupt(image, "gaussian_noise", 3))
    assert np.array_equal(corrupt(image, "gaussian_noise", 3, seed=np.int64(4)), corrupt(image, "gaussian_noise", 3, seed=4))
    with pytest.raises(UserError):
        corrupt(image, "stuck", 1, previous=np.zeros((2, 2), np.uint8))  # the previous frame is checked too
    assert (image == 200).all()  # the input is never modified


def test_random_flag_says_which_types_depend_on_the_seed():
    fixed = {n for n, s in REGISTRY.items() if not s.random}
    assert fixed == {"brightness", "camera_crash", "color_quant", "contrast", "defocus_blur", "gamma",
                     "gaussian_blur", "lag"}
    image = np.random.default_rng(0).integers(0, 256, (6, 8, 3), dtype=np.uint8)
    previous = np.zeros_like(image)
    for name in sorted(fixed):
        assert np.array_equal(corrupt(image, name, 3, seed=1, previous=previous),
                              corrupt(image, name, 3, seed=2, previous=previous)), name
    assert len({corrupt(image, "frame_lost", 3, seed=k).tobytes() for k in range(10)}) == 2  # lost or not


def test_corrupt_refuses_a_type_function_that_returns_another_shape_or_dtype(monkeypatch):
    import dataclasses
    image = np.full((2, 2, 3), 200, np.uint8)
    spec = REGISTRY["gamma"]
    for wrong in (lambda im, *a: im.astype(np.float32), lambda im, *a: im[:1].copy()):  # dtype; shape
        monkeypatch.setitem(REGISTRY, "gamma", dataclasses.replace(spec, fn=wrong))
        with pytest.raises(AssertionError):
            corrupt(image, "gamma", 1)
