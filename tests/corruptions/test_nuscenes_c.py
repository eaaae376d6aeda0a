"""nuScenes-C facts pinned (RoboBEV docs/CREATE.md, mmdet3d_plugin/corruptions.py, imagecorruptions'
tables), our implementations of its pixel corruptions checked against independent references."""
import colorsys
import math

import numpy as np
import pytest

from rctad.corruptions import nuscenes_c, robobev
from rctad.errors import UserError


def _img(h=24, w=40, seed=0):
    return np.random.default_rng(seed).integers(0, 256, size=(h, w, 3), dtype=np.uint8)


def test_folders_and_severities_are_robobevs():
    assert nuscenes_c.FOLDERS == ("CameraCrash", "FrameLost", "MotionBlur", "ColorQuant", "Brightness", "LowLight",
                                  "Fog", "Snow")
    assert nuscenes_c.LEVEL_NAMES == ("easy", "mid", "hard")
    sev = {k: v.severities for k, v in nuscenes_c.LEVELS.items()}
    assert sev == {"CameraCrash": (2, 4, 5), "FrameLost": (2, 4, 5), "MotionBlur": (2, 4, 5), "ColorQuant": (1, 2, 3),
                   "Brightness": (2, 4, 5), "LowLight": (2, 3, 4), "Fog": (2, 4, 5), "Snow": (1, 2, 3)}


def test_every_parameter_is_pinned():
    p = {k: v.params for k, v in nuscenes_c.LEVELS.items()}
    assert p["CameraCrash"] == (2, 4, 5)
    assert p["FrameLost"] == pytest.approx((2 / 6, 4 / 6, 5 / 6))
    assert p["MotionBlur"] == ((15, 5), (15, 12), (20, 15))
    assert p["ColorQuant"] == (4, 3, 2)
    assert p["Brightness"] == (.2, .4, .5)
    assert [c for c, _, _ in p["LowLight"]] == [.4, .3, .2]
    assert [n for _, n, _ in p["LowLight"]] == [120, 50, 30]
    assert [s for _, _, s in p["LowLight"]] == pytest.approx([.018, .026, .038])
    assert p["Fog"] == ((2.0, 2), (2.5, 1.5), (3.0, 1.4))
    assert p["Snow"] == ((0.1, 0.3, 3, 0.5, 10, 4, 0.8), (0.2, 0.3, 2, 0.5, 12, 4, 0.7),
                         (0.55, 0.3, 4, 0.9, 12, 8, 0.7))


def test_camera_crash_draws_with_replacement_per_export():
    for level, s in zip(nuscenes_c.LEVEL_NAMES, (2, 4, 5)):
        sets = [nuscenes_c.crashed_cameras("CameraCrash", level, seed) for seed in range(40)]
        assert all(1 <= len(c) <= s and c <= set(range(6)) for c in sets)
        assert any(len(c) < s for c in sets)          # duplicates happen: RoboBEV's choice(replace=True)
        assert sets[3] == nuscenes_c.crashed_cameras("CameraCrash", level, 3)


def test_bad_level_and_type_are_user_errors():
    with pytest.raises(UserError, match="easy, mid, hard"):
        nuscenes_c.level_index("extreme")
    with pytest.raises(UserError, match="CameraCrash"):
        nuscenes_c.get("Rain")


def test_posterize_keeps_the_top_bits():
    img = _img()
    for bits in (4, 3, 2):
        assert np.array_equal(robobev.posterize(img, bits), img & np.uint8((0xFF << (8 - bits)) & 0xFF))


def test_brightness_matches_an_hsv_round_trip():
    img = _img(6, 7)
    img[0, 0] = 0  # a black pixel becomes grey V'
    for shift in (.2, .4, .5):
        out = robobev.brightness(img, shift)
        for (y, x), px in np.ndenumerate(img[..., 0]):
            h, s, v = colorsys.rgb_to_hsv(*(img[y, x] / 255.0))
            ref = np.clip(np.array(colorsys.hsv_to_rgb(h, s, min(v + shift, 1.0))), 0, 1) * 255
            assert np.all(np.abs(out[y, x].astype(int) - np.floor(ref + 1e-9).astype(int)) <= 1)


def _shift_sum(x, radius, sigma, angle):
    """imagecorruptions' motion blur as a direct loop over the taps (border clamped)."""
    width = 2 * radius + 1
    k = np.exp(-np.arange(width) ** 2 / (2 * sigma * sigma))
    k /= k.sum()
    h, w = x.shape[:2]
    out = np.zeros(x.shape, np.float64)
    ys, xs = np.arange(h), np.arange(w)
    for i in range(width):
        dy = -math.ceil(i * math.sin(math.radians(angle)) - 0.5)
        dx = -math.ceil(i * math.cos(math.radians(angle)) - 0.5)
        out += k[i] * x[np.clip(ys - dy, 0, h - 1)][:, np.clip(xs - dx, 0, w - 1)]
    return out


@pytest.mark.parametrize("angle", [-45.0, -10.0, 0.0, 30.0])
def test_motion_blur_equals_the_shift_and_sum_definition(angle):
    img = _img(30, 50).astype(np.float32)
    ours = robobev._motion(img, 4, 3, angle)
    assert np.abs(ours - _shift_sum(img, 4, 3, angle)).max() < 1e-3


def test_plasma_is_normalised_and_seeded():
    a = robobev.plasma_fractal(64, 2.0, np.random.default_rng(1))
    b = robobev.plasma_fractal(64, 2.0, np.random.default_rng(1))
    assert a.shape == (64, 64) and a.min() == 0.0 and a.max() == 1.0 and np.array_equal(a, b)
    with pytest.raises(ValueError):
        robobev.plasma_fractal(48, 2.0, np.random.default_rng(0))


@pytest.mark.parametrize("folder", nuscenes_c.FOLDERS)
def test_every_level_runs_and_hard_is_not_milder_than_easy(folder):
    img = _img(45, 80, seed=3)
    spec = nuscenes_c.get(folder)
    outs = [spec.fn(img, spec.param(lv), np.random.default_rng(5), None) for lv in nuscenes_c.LEVEL_NAMES]
    for out in outs:
        assert out.shape == img.shape and out.dtype == np.uint8
    diff = [np.abs(o.astype(int) - img).mean() for o in outs]
    if folder not in ("CameraCrash", "FrameLost"):
        assert diff[2] >= diff[0] * 0.9, diff


def test_low_light_is_dark_and_fog_is_grey():
    img = _img(45, 80, seed=4)
    dark = robobev.low_light(img, nuscenes_c.get("LowLight").param("hard"), np.random.default_rng(0))
    assert dark.mean() < 0.25 * img.mean()
    fog = robobev.fog(img, nuscenes_c.get("Fog").param("hard"), np.random.default_rng(0))
    assert fog.std() < img.std()
