"""The alignment faults' rules pinned (issue 21), without a dataset: the lag source and its scene-start
clamp, Rodrigues' formula on hand-computed rotations, the extrinsic draw (six normals of the pixel seed,
rotation in degrees, shift in metres), cam_to_ego @ D, which schedules carry record faults, the
per-camera faults of `record_faults`, and the single-image views. The magnitudes' statistics and the
export paths are in tests/corruptions/test_alignment.py (it needs the conftest). Needs no conftest."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from rctad.corruptions import alignment, corrupt, faults
from rctad.corruptions.schedule import Schedule
from rctad.errors import UserError


def test_lag_source_clamps_to_the_first_frame():
    assert [alignment.lag_source(f, 2) for f in range(5)] == [0, 0, 0, 1, 2]
    assert alignment.lag_source(7, 5) == 2 and alignment.lag_source(np.int64(3), np.int64(1)) == 2
    assert alignment.LAG_FRAMES == (1, 2, 3, 4, 5) and alignment.RECORD_TYPES == ("lag", "extrinsic")


def test_rodrigues_on_hand_computed_rotations():
    assert np.array_equal(alignment.rotation_from_vector(np.zeros(3)), np.eye(3))
    quarter_z = alignment.rotation_from_vector([0.0, 0.0, math.pi / 2])  # x -> y, y -> -x
    assert np.allclose(quarter_z, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    c, s = math.cos(math.pi / 3), math.sin(math.pi / 3)
    assert np.allclose(alignment.rotation_from_vector([math.pi / 3, 0, 0]), [[1, 0, 0], [0, c, -s], [0, s, c]])
    assert np.allclose(alignment.rotation_from_vector([0, -math.pi / 3, 0]), [[c, 0, -s], [0, 1, 0], [s, 0, c]])
    w = np.array([0.3, -0.2, 0.5])  # any axis: a rotation by |w| about w / |w| (cv2's Rodrigues agrees)
    assert np.allclose(alignment.rotation_from_vector(w), cv2.Rodrigues(w)[0], atol=1e-12)


def test_extrinsic_delta_is_the_seeded_draw_in_degrees_and_metres():
    assert alignment.ROTATION_SIGMA_DEG == pytest.approx(tuple(math.degrees(2 * c / math.sqrt(2))
                                                               for c in (.002, .004, .006, .008, .010)))
    assert alignment.EXTRINSIC_PARAMS == tuple(zip(alignment.ROTATION_SIGMA_DEG, alignment.SHIFT_SIGMA_M))
    seed = np.random.SeedSequence([4, 1, 2])
    z = np.random.default_rng(np.random.SeedSequence([4, 1, 2])).standard_normal(6)
    assert np.array_equal(alignment.extrinsic_normals(seed), z)
    for s in (1, 3, 5):
        d = alignment.extrinsic_delta(s, np.random.SeedSequence([4, 1, 2]))
        assert np.allclose(d[:3, :3], cv2.Rodrigues(np.radians(alignment.ROTATION_SIGMA_DEG[s - 1]) * z[:3])[0])
        assert np.allclose(d[:3, 3], (0.04, 0.08, 0.12, 0.16, 0.20)[s - 1] * z[3:], rtol=1e-12)
        assert np.array_equal(d[3], [0, 0, 0, 1])
    cam_to_ego = np.array([[0, 0, 1, 1.5], [-1, 0, 0, 0.2], [0, -1, 0, 1.6], [0, 0, 0, 1]], float)
    shift = np.eye(4)
    shift[:3, 3] = (0.1, 0.0, 0.0)  # 10 cm along the camera's own x (right) = ego -y
    assert np.allclose(faults.perturb_cam_to_ego(cam_to_ego, shift)[:3, 3], (1.5, 0.1, 1.6))


def test_which_schedules_carry_record_faults():
    assert Schedule.parse("alignment").record_types() == ["lag", "extrinsic"]
    assert Schedule.parse("fog,extrinsic").record_types() == ["extrinsic"]
    assert Schedule.parse("all").record_types() == ["lag", "extrinsic"]
    assert not Schedule.parse("fog").has_record_faults() and Schedule.parse("lag").has_record_faults()


def test_record_faults_per_camera():
    lag = Schedule.parse("lag", "2", cameras="1,4")
    assert faults.record_faults(lag, "s", 0, 6) == [None] * 6  # frame 0: nothing earlier, no fault
    got = faults.record_faults(lag, "s", 3, 6)
    assert [f and (f.type, f.severity, f.source_frame) for f in got] == \
        [None, ("lag", 2, 1), None, None, ("lag", 2, 1), None]
    first = faults.record_faults(Schedule.parse("lag", "2", cameras="0"), "s", 1, 6)[0]
    assert (first.source_frame, first.delta) == (0, None)  # clamped to the first frame, still a fault
    ext = Schedule.parse("extrinsic", "4", cameras="2", seed=5)
    fault = faults.record_faults(ext, "scene-9", 2, 6)[2]
    assert fault.type == "extrinsic" and fault.severity == 4 and fault.source_frame is None
    assert np.array_equal(fault.delta, alignment.extrinsic_delta(4, ext.pixel_seed("scene-9", 2, 2)))
    assert faults.record_faults(Schedule.parse("fog", "4"), "s", 2, 6) == [None] * 6  # pixel types: none
    clean = Schedule.parse("lag", "1", frames="0")
    assert faults.record_faults(clean, "s", 3, 6) == [None] * 6  # no frame selected


def test_single_image_views():
    image = np.random.default_rng(0).integers(0, 256, (30, 40, 3), dtype=np.uint8)
    previous = np.zeros_like(image)
    out = alignment.lag_view(image, 2, None)
    assert np.array_equal(out, image) and out is not image
    out = alignment.lag_view(image, 2, None, previous)
    assert np.array_equal(out, previous) and out is not previous
    for bad in (np.zeros((30, 41, 3), np.uint8), np.zeros((30, 40, 3), np.float32)):
        with pytest.raises(UserError, match="lag: previous frame"):
            alignment.lag_view(image, 2, None, bad)
    for s in (1, 5):  # H = K R^T K^-1, K with focal .79 W at the image centre
        z = np.random.default_rng(3).standard_normal(6)
        rot = cv2.Rodrigues(np.radians(alignment.ROTATION_SIGMA_DEG[s - 1]) * z[:3])[0]
        k = np.array([[0.79 * 40, 0, 20], [0, 0.79 * 40, 15], [0, 0, 1]])
        hom = k @ rot.T @ np.linalg.inv(k)
        want = cv2.warpPerspective(image, hom, (40, 30), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        assert np.array_equal(corrupt(image, "extrinsic", s, seed=3), want), s
