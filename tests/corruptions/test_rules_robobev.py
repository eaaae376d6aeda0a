"""nuScenes-C's pixel functions (robobev.py) and level records (nuscenes_c.py) pinned (issue 21): the
truncation to uint8, brightness on black and white, low light, the diamond-square map on hand-computed
2 x 2 and loop-computed 4 x 4 grids, fog, the clipped zoom, snow, frame lost's draw, Camera Crash's
seed, the `--corrupt` names and the level record. Each formula as robobev.py's docstrings state it,
with the generator drawn in the same order. tests/corruptions/test_nuscenes_c.py pins RoboBEV's tables. No conftest."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.ndimage import zoom as nd_zoom

from rctad.corruptions import nuscenes_c, robobev
from rctad.errors import UserError


def _img(h=12, w=20, seed=0):
    return np.random.default_rng(seed).integers(0, 256, size=(h, w, 3), dtype=np.uint8)


def test_to_uint8_clips_then_truncates():
    got = robobev._to_uint8(np.array([-3.0, 0.0, 0.99, 1.0, 254.9, 255.0, 300.0]))
    assert got.tolist() == [0, 0, 0, 1, 254, 255, 255] and got.dtype == np.uint8


def test_brightness_black_becomes_grey_and_white_stays():
    img = np.zeros((1, 3, 3), np.uint8)
    img[0, 1], img[0, 2] = 255, (0, 51, 102)  # white; V = .4 with the hue kept
    out = robobev.brightness(img, 0.2)
    assert out[0, 0].tolist() == [51] * 3 and out[0, 1].tolist() == [255] * 3
    near = robobev.brightness(np.array([[[199, 200, 0]]], np.uint8), 0.2)  # 199 x 251 / 200 = 249.745
    assert near[0, 0].tolist() == [249, 251, 0]
    x = img[0, 2] / 255.0  # V .4 -> .6: every channel x 1.5, truncated
    assert out[0, 2].tolist() == np.floor(x * (0.6 / 0.4) * 255.0 + 1e-9).astype(int).tolist() == [0, 76, 153]


def test_low_light_stretches_squares_and_adds_both_noises():
    img = _img(seed=1)
    c, photons, sigma = nuscenes_c.get("LowLight").param("mid")
    rng = np.random.default_rng(2)
    x = img / 255.0
    y = ((x - x.min()) / (x.max() - x.min())) ** 2 * c
    y = np.clip(rng.poisson(y * photons) / photons, 0, 1)
    want = (np.clip(y + rng.normal(0, sigma, size=y.shape), 0, 1) * 255).astype(np.uint8)
    assert np.array_equal(robobev.low_light(img, (c, photons, sigma), np.random.default_rng(2)), want)
    flat = np.full((2, 2, 3), 90, np.uint8)  # max = min: y = 0, only the Gaussian noise is left
    rng = np.random.default_rng(3)
    rng.poisson(np.zeros((2, 2, 3)))
    want = (np.clip(rng.normal(0, 0.5, size=(2, 2, 3)), 0, 1) * 255).astype(np.uint8)
    assert np.array_equal(robobev.low_light(flat, (0.4, 50, 0.5), np.random.default_rng(3)), want)


def test_plasma_two_by_two_by_hand():
    u = np.random.default_rng(4).uniform(-100, 100, 3)  # one draw per stage, shape (1, 1)
    centre = 100 * u[0]  # mean of four zero corners + wibble U(-wibble, wibble)
    grid = np.array([[0.0, centre / 2 + 100 * u[1]], [centre / 2 + 100 * u[2], centre]])  # diamonds: 2 centres / 4
    grid -= grid.min()
    assert np.allclose(robobev.plasma_fractal(2, 2.0, np.random.default_rng(4)), grid / grid.max(), atol=1e-12)


def _plasma_loops(size, decay, rng):
    """Diamond-square on a torus, point by point (draws in the vectorised code's row-major order)."""
    g = np.zeros((size, size))
    step, wib = size, 100.0
    while step >= 2:
        half = step // 2
        idx = range(0, size, step)
        u = rng.uniform(-wib, wib, (len(idx), len(idx)))
        for a, i in enumerate(idx):
            for b, j in enumerate(idx):
                g[i + half, j + half] = (g[i, j] + g[(i + step) % size, j] + g[i, (j + step) % size]
                                         + g[(i + step) % size, (j + step) % size]) / 4 + wib * u[a, b]
        for first_row, first_col in ((0, half), (half, 0)):  # diamonds on the corner rows, then the centre rows
            rows, cols = range(first_row, size, step), range(first_col, size, step)
            u = rng.uniform(-wib, wib, (len(rows), len(cols)))
            for a, i in enumerate(rows):
                for b, j in enumerate(cols):
                    g[i, j] = (g[(i - half) % size, j] + g[(i + half) % size, j] + g[i, (j - half) % size]
                               + g[i, (j + half) % size]) / 4 + wib * u[a, b]
        step, wib = half, wib / decay
    g -= g.min()
    return g / g.max()


def test_plasma_matches_a_point_by_point_diamond_square():
    got = robobev.plasma_fractal(8, 1.7, np.random.default_rng(5))
    assert np.allclose(got, _plasma_loops(8, 1.7, np.random.default_rng(5)), atol=1e-9)
    for bad in (3, 6, 12):
        with pytest.raises(ValueError, match="power of two"):
            robobev.plasma_fractal(bad, 2.0, np.random.default_rng(0))


def test_fog_adds_the_map_and_rescales_by_the_peak():
    img = _img(5, 9, seed=6)  # map size 16: the next power of two >= 9
    c, decay = nuscenes_c.get("Fog").param("easy")
    x = img / 255.0
    peak = x.max()
    x = x + c * robobev.plasma_fractal(16, decay, np.random.default_rng(7))[:5, :9, None]
    want = (np.clip(x * peak / (peak + c), 0, 1) * 255).astype(np.uint8)
    assert np.array_equal(robobev.fog(img, (c, decay), np.random.default_rng(7)), want)
    for (h, w), size in (((3, 8), 8), ((1, 1), 4)):  # 8 is its own power of two; 3 at least
        one = _img(h, w, seed=12)
        x = one / 255.0
        peak = x.max()
        x = x + c * robobev.plasma_fractal(size, decay, np.random.default_rng(7))[:h, :w, None]
        want = (np.clip(x * peak / (peak + c), 0, 1) * 255).astype(np.uint8)
        assert np.array_equal(robobev.fog(one, (c, decay), np.random.default_rng(7)), want), (h, w)


def test_clipped_zoom_takes_the_central_part():
    layer = np.arange(36, dtype=np.float64).reshape(6, 6)
    got = robobev._clipped_zoom(layer, 2.0)  # centre 3 x 3 from (1, 1), zoomed to 6 x 6
    assert np.allclose(got, nd_zoom(layer[1:4, 1:4], 2.0, order=1)[:6, :6])
    odd = np.arange(35, dtype=np.float64).reshape(5, 7)
    assert np.allclose(robobev._clipped_zoom(odd, 3.0), nd_zoom(odd[1:3, 2:5], 3.0, order=1)[:5, :7])


def test_snow_layer_threshold_blur_and_blend():
    img = _img(16, 20, seed=8)
    mean, sd, factor, threshold, radius, sigma, keep = nuscenes_c.get("Snow").param("mid")
    rng = np.random.default_rng(9)
    x = img.astype(np.float32) / 255.0
    layer = robobev._clipped_zoom(rng.normal(mean, sd, size=(16, 20)), factor)
    layer[layer < threshold] = 0
    layer = robobev._motion(np.clip(layer, 0, 1), radius, sigma, float(rng.uniform(-135.0, -45.0)))
    layer = (np.round(layer * 255.0).astype(np.uint8) / 255.0)[..., None]
    grey = cv2.cvtColor(x, cv2.COLOR_RGB2GRAY)[..., None]  # channel 0 read as red
    x = keep * x + (1 - keep) * np.maximum(x, grey * 1.5 + 0.5)
    want = (np.clip(x + layer + np.rot90(layer, k=2), 0, 1) * 255).astype(np.uint8)
    assert np.array_equal(robobev.snow(img, (mean, sd, factor, threshold, radius, sigma, keep),
                                       np.random.default_rng(9)), want)


def test_motion_blur_draws_its_angle():
    img = _img(10, 14, seed=10)
    angle = float(np.random.default_rng(11).uniform(-45.0, 45.0))
    want = (np.clip(robobev._motion(img, 15, 5, angle), 0, 255)).astype(np.uint8)
    assert np.array_equal(robobev.motion_blur(img, (15, 5), np.random.default_rng(11)), want)
    k = robobev.motion_kernel(2, 1.0, 0.0)  # taps i = 0..4 at dx = -ceil(i - .5) = 0, -1 .. -4: right of the centre
    w = np.exp(-np.arange(5) ** 2 / 2.0)
    assert k.shape == (9, 9) and np.allclose(k[4, 4:], w / w.sum()) and k[4, 4:].sum() == pytest.approx(k.sum())


def test_lost_and_black():
    img = _img(2, 2)
    assert not robobev.black(img).any() and robobev.black(img).shape == img.shape

    class Draw:
        def __init__(self, value):
            self.value = value

        def random(self):
            return self.value
    assert not robobev.lost(img, 0.5, Draw(0.4999)).any()
    kept = robobev.lost(img, 0.5, Draw(0.5))  # a draw equal to p is not lost (strict <)
    assert np.array_equal(kept, img) and kept is not img


def test_camera_crash_seed_and_level_records():
    rng = np.random.default_rng(np.random.SeedSequence([7, 3, 1]))  # purpose 7, seed, level index
    want = frozenset(int(i) for i in rng.choice(6, size=4, replace=True))
    assert nuscenes_c.crashed_cameras("CameraCrash", "mid", 3) == want
    level = nuscenes_c.NuScenesCLevel("Fog", "hard", 2)
    assert level.severity == 5 and level.record() == {"type": "Fog", "severity": 5, "level": "hard", "seed": 2}
    assert nuscenes_c.NuScenesCLevel("Snow", "easy").seed == 0
    for bad in (-1, True, 1.5):
        with pytest.raises(UserError, match="seed must be a non-negative integer"):
            nuscenes_c.NuScenesCLevel("Fog", "mid", bad)
    assert nuscenes_c.NuScenesCLevel("Fog", "mid", np.int64(4)).seed == 4
    assert [nuscenes_c.level_index(lv) for lv in ("easy", "mid", "hard")] == [0, 1, 2]
    assert nuscenes_c.get("Fog").param("mid") == (2.5, 1.5) and nuscenes_c.NUM_CAMERAS == 6


def test_corrupt_lists_naming_nuscenes_c_types():
    assert nuscenes_c.types_named("fog,snow") is None  # ours only
    assert nuscenes_c.types_named("Fog") == ["Fog"] and nuscenes_c.types_named(" Snow:hard , Fog ") == ["Snow", "Fog"]
    assert nuscenes_c.types_named("nuscenes-c") == list(nuscenes_c.FOLDERS)
    assert nuscenes_c.types_named("Fog,,") == ["Fog"]
    with pytest.raises(UserError, match="do not mix nuScenes-C types"):
        nuscenes_c.types_named("Fog,fog")
    with pytest.raises(UserError, match="unknown corruption 'fgo'"):
        nuscenes_c.types_named("Fog,fgo")


def test_imagecorruptions_tables_as_printed_at_every_severity():
    # bethgelab/imagecorruptions imagecorruptions/corruptions.py, `c = [...][severity - 1]` of each function;
    # the levels read only some rows (e.g. Snow 1-3), the rest are pinned so the tables stay the published ones
    assert [nuscenes_c._ic_motion(s) for s in range(1, 6)] == [(10, 3), (15, 5), (15, 8), (15, 12), (20, 15)]
    assert [nuscenes_c._ic_fog(s) for s in range(1, 6)] == [(1.5, 2), (2.0, 2), (2.5, 1.7), (2.5, 1.5), (3.0, 1.4)]
    assert [nuscenes_c._ic_brightness(s) for s in range(1, 6)] == [.1, .2, .3, .4, .5]
    assert [nuscenes_c._ic_snow(s) for s in range(1, 6)] == [
        (0.1, 0.3, 3, 0.5, 10, 4, 0.8), (0.2, 0.3, 2, 0.5, 12, 4, 0.7), (0.55, 0.3, 4, 0.9, 12, 8, 0.7),
        (0.55, 0.3, 4.5, 0.85, 12, 8, 0.65), (0.55, 0.3, 2.5, 0.85, 12, 12, 0.55)]
    # RoboBEV LowLight indexes its lists by s itself (module docstring): c, 10 x photons, .1 x sigma
    got = [nuscenes_c._robobev_low_light(s) for s in range(5)]
    assert [g[0] for g in got] == [.6, .5, .4, .3, .2] and [g[1] for g in got] == [600, 250, 120, 50, 30]
    assert [g[2] for g in got] == pytest.approx([.008, .012, .018, .026, .038])
