"""The pixel rules of the corruption families pinned (issue 21): each formula of blur.py, noise.py,
exposure.py, weather.py and occlusion.py on tiny images with hand-computed values, or against a numpy
replica of the formula its docstring states (the replica draws from the same generator in the same
order, so any change of a constant, a range, a rounding or a draw order shows). The severity tables
themselves are pinned in test_rules_corruptions.py. Needs no conftest (benchmarks/mutation.py runs it
with --noconftest)."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from rctad.corruptions import corrupt
from rctad.corruptions import exposure, occlusion, weather
from rctad.corruptions.base import at_working_scale, blend, noise_bytes, normal_table, random_bytes
from rctad.corruptions.blur import disk_kernel, line_kernel

REF = (256, 704)  # (H, W) of the reference image: length_scale 1 exactly


def rand_image(h: int, w: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


# --- blur.py ---------------------------------------------------------------------------------------

def test_line_kernel_is_a_centred_segment_with_a_one_pixel_floor():
    k = line_kernel(3.0, 0.0)  # n = 2 ceil(3/2 + 1) + 1 = 7; |x| <= 1.5 covers columns -1..1, |y| <= .5 row 0
    want = np.zeros((7, 7), np.float32)
    want[3, 2:5] = 1 / 3
    assert k.shape == (7, 7) and np.allclose(k, want, atol=1e-7)
    assert np.allclose(line_kernel(3.0, 90.0), want.T, atol=1e-7)
    # length 25/8: the samples at x = +-25/16 lie on the ends and count (<=): 8 of 64 in columns +-2
    edge = line_kernel(25 / 8, 0.0)[3]
    assert np.allclose(edge, np.array([0, 8, 64, 64, 64, 8, 0]) / 208, atol=1e-7)
    assert line_kernel(4.0, 10.0).shape == (7, 7) and line_kernel(4.1, 10.0).shape == (9, 9)
    # below 1 px the segment is drawn 1 px long: equal to the 1 px one, not to a 2 px or a shorter one
    assert np.array_equal(line_kernel(0.5, 45.0), line_kernel(1.0, 45.0))
    assert not np.allclose(line_kernel(1.0, 45.0), line_kernel(2.0, 45.0), atol=1e-3)


def _disk_oracle(r_sq_16: int, n: int) -> np.ndarray:
    """Exact coverage counts of a disk with radius^2 = r_sq_16 / 256: the 8 x 8 sub-pixel samples of
    each pixel sit at odd multiples of 1/16 from the kernel centre (integer arithmetic)."""
    counts = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            for a in range(8):
                for b in range(8):
                    x, y = 16 * (j - n // 2) + 2 * a - 7, 16 * (i - n // 2) + 2 * b - 7  # sixteenths
                    counts[i, j] += x * x + y * y <= r_sq_16
    return counts / counts.sum()


def test_disk_kernel_counts_samples_on_the_circle_and_falls_back_to_the_identity():
    # radius^2 = 82/256: the samples (9, 1) / 16 lie exactly on the circle and are inside (<=)
    k = disk_kernel(math.sqrt(82) / 16)
    assert k.shape == (5, 5) and np.allclose(k, _disk_oracle(82, 5), atol=1e-7)  # n = 2 ceil(.57 + .5) + 1
    assert not np.allclose(k, _disk_oracle(81, 5), atol=1e-4)  # the strict twin differs
    assert disk_kernel(1.0).shape == (5, 5) and disk_kernel(2.0).shape == (7, 7)  # 2 ceil(r + .5 + 2 a) + 1
    assert disk_kernel(0.2, 0.5).shape == (5, 5)  # 2 ceil(.2 + .5 + 2 x .5) + 1, not 3 x .5
    assert disk_kernel(1.0, 0.5).shape == (7, 7) and np.allclose(disk_kernel(1.5), _disk_oracle(576, 5), atol=1e-7)
    ident = np.zeros((3, 3), np.float32)
    ident[1, 1] = 1.0
    assert np.array_equal(disk_kernel(0.01), ident)  # no sample inside: the identity, not 0 / 0
    soft = disk_kernel(0.01, 0.3)  # n = 5: the identity softened, still centred
    assert soft.shape == (5, 5) and np.unravel_index(soft.argmax(), soft.shape) == (2, 2)
    assert np.allclose(soft, soft.T) and np.allclose(soft, soft[::-1, ::-1]) and soft.sum() == pytest.approx(1.0)


@pytest.mark.parametrize("severity, factor, sigma", [(1, 1, 1.0), (3, 2, math.sqrt(9 - 1) / 2),
                                                     (5, 4, math.sqrt(36 - 4) / 4)])
def test_gaussian_blur_working_scale_and_its_variance_correction(severity, factor, sigma):
    # sigma 1 / 3 / 6 ref px on the reference image: f = int(s / 1.5) = 1 / 2 / 4, s_small = sqrt(s^2 - f^2/4) / f
    image = rand_image(*REF)
    want = at_working_scale(image, factor, lambda im: cv2.GaussianBlur(im, (0, 0), sigma))
    assert np.array_equal(corrupt(image, "gaussian_blur", severity), want)


@pytest.mark.parametrize("size, severity, factor, length", [(REF, 2, 1, 12.0), ((512, 1408), 3, 2, 16.0),
                                                            ((512, 1408), 5, 2, 30.0)])
def test_motion_blur_draws_its_angle_and_halves_long_lines(size, severity, factor, length):
    # length 12 ref px (f = 1); 16 ref px on a 2x image = 32 px: f = min(2, int(32 / 16)) = 2, kernel 16 px;
    # 30 ref px there = 60 px: int(60 / 16) = 3, capped at f = 2
    image = rand_image(*size, seed=1)
    angle = float(np.random.default_rng(9).uniform(-45.0, 45.0))
    want = at_working_scale(image, factor, lambda im: cv2.filter2D(im, -1, line_kernel(length, angle)))
    assert np.array_equal(corrupt(image, "motion_blur", severity, seed=9), want)


@pytest.mark.parametrize("severity, factor, radius, alias", [(1, 1, 3.0, 0.1), (3, 2, 3.0, 0.25),
                                                             (5, 3, 10 / 3, 0.5 / 3)])
def test_defocus_blur_disk_and_working_scale(severity, factor, radius, alias):
    # (radius, alias) = (3, .1) / (6, .5) / (10, .5) ref px: f = int(r / 3) = 1 / 2 / 3, both divided by f
    image = rand_image(*REF, seed=2)
    want = at_working_scale(image, factor, lambda im: cv2.filter2D(im, -1, disk_kernel(radius, alias)))
    assert np.array_equal(corrupt(image, "defocus_blur", severity), want)


# --- noise.py --------------------------------------------------------------------------------------

SHAPES = [(5, 7), (2735, 8)]  # one strip; two strips (a strip is max(4, 65536 // (3 W)) rows)


@pytest.mark.parametrize("hw", SHAPES)
def test_gaussian_and_shot_noise_are_the_stated_sums_of_byte_quantiles(hw):
    image = rand_image(*hw, seed=3)
    ab = noise_bytes(np.random.default_rng(11), image.shape)
    half = normal_table()
    z = half[ab[0]] + half[ab[1]]  # (H, W, 3) float32
    for s, sigma, photons in zip(range(1, 6), (.08, .12, .18, .26, .38), (60, 25, 12, 5, 3)):
        t = normal_table(sigma * 255.0, np.int16).astype(int)  # each half rounded to whole levels
        want = np.clip(image.astype(int) + t[ab[0]] + t[ab[1]], 0, 255)
        assert np.array_equal(corrupt(image, "gaussian_noise", s, seed=11), want), s
        sd = np.sqrt(np.arange(256, dtype=np.float32) * np.float32(255.0 / photons))  # sqrt(x / photons), 0..255
        exact = image.astype(np.float32) + sd[image] * z
        got = corrupt(image, "shot_noise", s, seed=11).astype(int)
        off = got != np.clip(np.rint(exact), 0, 255)  # only exact ties (x.5) may round the other way in cv2
        assert np.all(exact[off] % 1 == 0.5) and np.abs(got - exact)[off].max(initial=0) <= 0.5, s


@pytest.mark.parametrize("hw", SHAPES)
def test_impulse_noise_hits_values_below_twice_the_amount_and_salts_by_the_low_bit(hw):
    image = rand_image(*hw, seed=4)
    u = random_bytes(np.random.default_rng(11), image.size * 2).view(np.uint16).reshape(image.shape)
    for s, amount in zip(range(1, 6), (.03, .06, .09, .17, .27)):
        hit = u < 2 * round(amount * 32768)
        want = np.where(hit, (u & 1) * 255, image)
        assert np.array_equal(corrupt(image, "impulse_noise", s, seed=11), want), s
    # a 16-bit draw of exactly 2 round(a 32768) is not hit: the boundary
    n = 2 * round(0.03 * 32768)
    one = np.full((1, 1, 3), 100, np.uint8)
    for draw, hit in [(n - 2, True), (n - 1, True), (n, False), (n + 1, False)]:
        assert _impulse_with_draw(one, draw) == (255 * (draw & 1) if hit else 100), draw


def _impulse_with_draw(image, draw: int) -> int:
    """impulse_noise at .03 on one value whose 16-bit draw is `draw` (a generator stub)."""
    class Stub:
        def integers(self, lo, hi, size, dtype, endpoint):
            return np.array([draw] * 3 + [0] * (size * 4 - 3), np.uint16).view(np.uint64)[:size]
    from rctad.corruptions.noise import impulse_noise
    return int(impulse_noise(image, 0.03, Stub())[0, 0, 0])


# --- exposure.py -----------------------------------------------------------------------------------

def test_brightness_raises_the_hsv_value_by_shift_times_255_rounded_half_even():
    grey = np.full((2, 3, 3), 100, np.uint8)
    assert (corrupt(grey, "brightness", 1) == 126).all()  # 100 + 25.5 = 125.5 -> 126
    assert (corrupt(grey, "brightness", 5) == 228).all()  # 100 + 127.5 = 227.5 -> 228
    assert (corrupt(np.full((1, 1, 3), 200, np.uint8), "brightness", 5) == 255).all()  # saturated
    red = np.zeros((1, 1, 3), np.uint8)
    red[..., 2] = 100  # BGR: hue 0, saturation 255, V 100 -> V 151 (100 + 51)
    assert corrupt(red, "brightness", 2)[0, 0].tolist() == [0, 0, 151]


def test_low_light_constants_and_formula():
    assert exposure.LOW_LIGHT_PHOTONS == 400.0 and exposure.LOW_LIGHT_READ_NOISE == 0.004
    for hw in SHAPES:
        image = rand_image(*hw, seed=5)
        ab = noise_bytes(np.random.default_rng(11), image.shape)
        half = normal_table()
        z = half[ab[0]] + half[ab[1]]
        levels = np.arange(256, dtype=np.float32)
        for s, c in zip(range(1, 6), (.5, .4, .35, .3, .2)):
            mean = (c * (levels / 255.0) ** 2).astype(np.float32)  # linear light, darkened
            sd = np.sqrt(mean / 400.0 + 0.004 ** 2).astype(np.float32)  # shot + read noise
            want = np.clip(np.rint(np.sqrt(np.maximum(mean[image] + sd[image] * z, 0.0)) * 255.0), 0, 255)
            assert np.array_equal(corrupt(image, "low_light", s, seed=11), want), (hw, s)


def test_contrast_scales_around_each_channel_mean():
    image = np.zeros((2, 2, 3), np.uint8)
    image[0, :, 0], image[1, :, 0] = 0, 100  # channel 0 mean 50
    image[0, :, 1], image[1, :, 1] = 20, 60  # channel 1 mean 40
    image[..., 2] = 77  # a flat channel stays
    out = corrupt(image, "contrast", 1)  # factor .4
    assert out[:, 0, 0].tolist() == [30, 70] and out[:, 0, 1].tolist() == [32, 48] and (out[..., 2] == 77).all()
    out = corrupt(image, "contrast", 5)  # factor .05: 47.5 -> 48, 52.5 -> 52 (half to even)
    assert out[:, 0, 0].tolist() == [48, 52] and out[:, 0, 1].tolist() == [39, 41]


def test_gamma_is_the_tone_curve_x_to_the_g():
    image = np.array([[[0, 128, 255], [64, 200, 1]]], np.uint8)
    for s, g in zip(range(1, 6), (1.5, 2.0, 2.5, 3.0, 4.0)):
        want = [[[round(255 * (v / 255) ** g) for v in px] for px in row] for row in image.tolist()]
        assert corrupt(image, "gamma", s).tolist() == want, s
    assert corrupt(image, "gamma", 2)[0, 0].tolist() == [0, 64, 255]  # 255 (128/255)^2 = 64.25


# --- weather.py ------------------------------------------------------------------------------------

def test_color_quant_rounds_to_the_nearest_of_evenly_spaced_levels():
    values = np.array([[[0, 4, 5], [42, 43, 127], [128, 250, 255]]], np.uint8)
    assert corrupt(values, "color_quant", 5).tolist() == [[[0, 0, 0], [0, 85, 85], [170, 255, 255]]]  # 4 levels
    assert corrupt(values, "color_quant", 1).tolist() == [[[0, 0, 8], [41, 41, 123], [132, 247, 255]]]  # 32


def _fractal_replica(shape, cell, rng, octaves=5):
    h, w = shape
    gh, gw = max(2, math.ceil(h / cell) + 1), max(2, math.ceil(w / cell) + 1)
    field = rng.standard_normal((gh, gw)).astype(np.float32)
    for octave in range(1, octaves):
        gh, gw = gh * 2, gw * 2
        field = cv2.resize(field, (gw, gh), interpolation=cv2.INTER_LINEAR)
        field += 0.5 ** octave * rng.standard_normal((gh, gw)).astype(np.float32)
    field = cv2.resize(field, (w, h), interpolation=cv2.INTER_LINEAR)
    return (field - field.mean()) / field.std()


def test_fractal_field_octaves_and_normalisation():
    got = weather.fractal_field((30, 50), 16.0, np.random.default_rng(1))
    assert np.allclose(got, _fractal_replica((30, 50), 16.0, np.random.default_rng(1)), atol=1e-5)
    assert abs(float(got.mean())) < 1e-5 and float(got.std()) == pytest.approx(1.0, abs=1e-5)
    rng = np.random.default_rng(2)
    weather.fractal_field((5, 7), 4.0, rng, octaves=2)  # grids 3 x 3 (ceil(5/4) + 1, ceil(7/4) + 1), then 6 x 6
    rest = np.random.default_rng(2)
    rest.standard_normal(9 + 36)
    assert rng.standard_normal() == rest.standard_normal()  # exactly those draws
    flat = weather.fractal_field((1, 1), 100.0, np.random.default_rng(0), octaves=1)
    assert flat.shape == (1, 1) and np.isfinite(flat).all()  # a zero std is not divided by


@pytest.mark.parametrize("size", [(40, 60), (1, 60), (40, 1), (184, 600), (185, 600), (384, 1056)])  # 1: 2 rows kept
def test_fog_opacity_formula_and_airlight(size):  # grid rows at cells 219/220/221: 184: 3/2/2, 185: 3/3/2
    h, w = size
    black = np.zeros((h, w, 3), np.uint8)
    scale = math.hypot(w, h) / math.hypot(704, 256)
    f = max(1.0, scale)
    gh, gw = max(2, round(h / f)), max(2, round(w / f))
    for s, beta in zip((1, 4), (.36, .92)):
        rng = np.random.default_rng(3)
        density = np.clip(1 + 0.25 * _fractal_replica((gh, gw), 220 * scale / f, rng), 0.2, 2.0)
        density *= np.linspace(1.3, 0.65, gh, dtype=np.float32)[:, None]  # far (top) denser
        opacity = cv2.resize((1 - np.exp(-beta * density)).astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
        want = blend(black, (214, 208, 200), opacity)
        assert np.array_equal(corrupt(black, "fog", s, seed=3), want), s
    air = np.broadcast_to(np.array([214, 208, 200], np.uint8), (h, w, 3)).copy()
    assert np.array_equal(corrupt(air, "fog", 5, seed=0), air)  # haze of the airlight's own colour


def test_fog_mean_opacity_is_about_the_documented_one():
    black = np.zeros((*REF, 3), np.uint8)
    for s, want in zip(range(1, 6), (.3, .4, .5, .6, .7)):
        got = np.mean([corrupt(black, "fog", s, seed=k)[..., 0].mean() / 214 for k in range(3)])
        assert abs(got - want) < 0.04, (s, got)


def test_snow_haze_table_and_flakes():
    table = weather._haze_table(0.1)[:, 0]  # v (1 - .1) + (250, 248, 245) .1
    assert table[0].tolist() == [25, 25, 24] and table[255].tolist() == [254, 254, 254]
    assert table[100].tolist() == [115, 115, 114]  # 90 + 25 / 24.8 / 24.5 -> 115, 115, 114 (half even)
    image = rand_image(20, 30, seed=6)
    rng = np.random.default_rng(0)
    assert np.array_equal(weather.snow(image, (0, 1.0, 0.1), rng), cv2.LUT(image, weather._haze_table(0.1)))
    assert weather.SNOW_MAX_FLAKES == 3000 and weather.SNOW_WHITE == (250, 248, 245)
    for thin in ((2000, 1, 3), (1, 2000, 3)):  # the flake grid keeps at least one row and column
        assert corrupt(np.zeros(thin, np.uint8), "snow", 1, seed=0).shape == thin


def test_flake_dots_draw_every_flake_once_and_near_ones_twice_as_large():
    grid, r = (60, 80), 2.0
    layer = weather._flake_dots(grid, 40, r, np.random.default_rng(4))
    rng = np.random.default_rng(4)
    xy = rng.uniform([0, 0], [80, 60], size=(3000, 2))
    value = rng.uniform(0.6, 1.0, size=3000)
    near = rng.random(3000) < 0.25
    want = np.zeros(grid, np.float32)
    for i in range(40):
        cv2.circle(want, (int(xy[i, 0] * 16), int(xy[i, 1] * 16)), int((2.0 if near[i] else 1.0) * r * 16),
                   float(value[i]), -1, cv2.LINE_AA, 4)
    assert np.array_equal(layer, want) and 5 < near[:40].sum() < 20
    small = weather._flake_dots(grid, 40, 0.05, np.random.default_rng(4))  # 0.05 x 16 < 1: radius 1/16 px
    want = np.zeros(grid, np.float32)
    for i in range(40):
        cv2.circle(want, (int(xy[i, 0] * 16), int(xy[i, 1] * 16)), max(1, int((2.0 if near[i] else 1.0) * 0.8)),
                   float(value[i]), -1, cv2.LINE_AA, 4)
    assert np.array_equal(small, want)
    assert np.array_equal(weather._flake_dots(grid, 5000, r, np.random.default_rng(4)),
                          weather._flake_dots(grid, 3000, r, np.random.default_rng(4)))  # capped at 3000


def test_snow_streaks_the_flakes_along_a_slant_and_blends_them_white():
    image = rand_image(*REF, seed=7)
    count, radius, haze = 900, 0.8, 0.16  # severity 2
    rng = np.random.default_rng(5)
    slant = float(rng.uniform(-20.0, 20.0))
    dots = weather._flake_dots(REF, count, radius, rng)
    length = 4 * radius + 1
    streak = line_kernel(length, 90 + slant) * (0.9 * length / (2 * radius + 1))
    flakes = np.clip(cv2.filter2D(dots, -1, streak), 0.0, 1.0)
    want = blend(cv2.LUT(image, weather._haze_table(haze)), (250, 248, 245), flakes)
    assert np.array_equal(corrupt(image, "snow", 2, seed=5), want)


# --- occlusion.py ----------------------------------------------------------------------------------

def test_rotated_rect_corners_in_fixed_point():
    assert occlusion._rotated_rect((10, 20), 2, 1, 0).tolist() == [[128, 304], [192, 304], [192, 336], [128, 336]]
    # 90 deg: (x, y) -> (x cos - y sin, x sin + y cos) about the centre; (-2, -1) -> (1, -2)
    assert occlusion._rotated_rect((10, 20), 2, 1, 90).tolist() == [[176, 288], [176, 352], [144, 352], [144, 288]]


def _layout_replica(h, w, rng):
    return {"n": int(rng.integers(1, 4)), "centre": rng.uniform([0.1 * w, 0.1 * h], [0.9 * w, 0.9 * h], size=(3, 2)),
            "aspect": np.exp(rng.uniform(np.log(0.5), np.log(2.0), size=3)), "angle": rng.uniform(-30.0, 30.0, size=3),
            "colour": rng.integers(0, 256, size=(3, 3))}


def test_patches_cover_the_area_fraction_in_one_to_three_rectangles():
    image = np.full((60, 90, 3), 128, np.uint8)
    assert {occlusion._patch_layout(image, np.random.default_rng(k))["n"] for k in range(40)} == {1, 2, 3}
    for seed in range(6):
        lay = _layout_replica(60, 90, np.random.default_rng(seed))
        got = occlusion._patch_layout(image, np.random.default_rng(seed))
        assert all(np.array_equal(got[key], lay[key]) for key in lay)
        area = 0.14 * 60 * 90 / lay["n"]  # severity 3: split evenly
        want = image.copy()
        for i in range(lay["n"]):
            half_w, half_h = math.sqrt(area * lay["aspect"][i]) / 2, math.sqrt(area / lay["aspect"][i]) / 2
            pts = occlusion._rotated_rect(lay["centre"][i], half_w, half_h, lay["angle"][i])
            cv2.fillPoly(want, [pts], [int(v) for v in lay["colour"][i]], cv2.LINE_8, 4)
        assert np.array_equal(corrupt(image, "patch", 3, seed=seed), want), seed


def test_ellipse_alpha_ramps_over_the_feather():
    # axes (2, 1), feather .35: alpha = clip((1.35 - rho) / .7, 0, 1); rho = 0, .5, 1, 1.5 along x
    alpha = occlusion._ellipse_alpha((0, 0), (2, 1), 0.0, 0.35, (0, 2, 0, 4))
    assert np.allclose(alpha, [[1, 1, 0.5, 0], [0.5, 0.5 * (1.35 - math.sqrt(1.25)) / 0.35, 0, 0]])
    moved = occlusion._ellipse_alpha((1, 0), (2, 1), 0.0, 0.35, (0, 1, 0, 4))  # centre x = 1: rho = |x - 1| / 2
    assert np.allclose(moved, [[1, 1, 1, 0.5]])
    tilted = occlusion._ellipse_alpha((2.0, 1.5), (2, 1), 30.0, 0.35, (0, 4, 0, 5))  # u, v: the axes turned by 30 deg
    c30, s30 = math.cos(math.radians(30)), math.sin(math.radians(30))
    for (y, x), got in np.ndenumerate(tilted):
        u, v = (x - 2.0) * c30 + (y - 1.5) * s30, -(x - 2.0) * s30 + (y - 1.5) * c30
        assert got == pytest.approx(min(1, max(0, (1.35 - math.hypot(u / 2, v)) / 0.7)), abs=1e-6), (y, x)
    turned = occlusion._ellipse_alpha((0, 0), (2, 1), 90.0, 0.35, (0, 3, 0, 3))  # long axis along y now
    assert np.allclose(turned[:, 0], [1, 1, 0.5]) and np.allclose(turned[0], [1, 0.5, 0], atol=1e-6)


def test_feathered_patch_is_ellipses_of_the_area_with_soft_edges():
    image = np.full((60, 90, 3), 128, np.uint8)
    for seed in range(4):
        lay = _layout_replica(60, 90, np.random.default_rng(seed))
        area = 0.22 * 60 * 90 / lay["n"]  # severity 4
        want = image.copy()
        for i in range(lay["n"]):
            a, b = math.sqrt(area * lay["aspect"][i] / math.pi), math.sqrt(area / lay["aspect"][i] / math.pi)
            reach = 1.35 * max(a, b)
            cx, cy = lay["centre"][i]
            box = (max(0, int(cy - reach)), min(60, int(cy + reach) + 1),
                   max(0, int(cx - reach)), min(90, int(cx + reach) + 1))
            alpha = occlusion._ellipse_alpha((cx, cy), (a, b), lay["angle"][i], 0.35, box)
            region = want[box[0]:box[1], box[2]:box[3]]
            want[box[0]:box[1], box[2]:box[3]] = blend(region, tuple(int(v) for v in lay["colour"][i]), alpha)
        assert np.array_equal(corrupt(image, "feathered_patch", 4, seed=seed), want), seed


@pytest.mark.parametrize("size, severity, coverage", [((40, 60), 3, .10), ((512, 1408), 3, .10), ((20, 30), 1, .03)])
def test_lens_dirt_is_the_stated_splashes(size, severity, coverage):  # 20 x 30: blob axes of 1 px
    h, w = size
    image = np.full((h, w, 3), 200, np.uint8)
    f = max(1.0, math.hypot(w, h) / math.hypot(704, 256))
    gh, gw = max(1, round(h / f)), max(1, round(w / f))
    rng = np.random.default_rng(8)
    n = int(rng.integers(2, 6))
    centres = rng.uniform([0, 0], [gw, gh], size=(5, 2))
    d_angle, d_dist = rng.uniform(0, 2 * np.pi, size=(5, 8)), rng.uniform(1.1, 2.2, size=(5, 8))
    d_size, axes_k = rng.uniform(0.12, 0.35, size=(5, 8)), rng.uniform(0.7, 1.3, size=(5, 2))
    b_angle = rng.uniform(0, 180, size=5)
    mud = np.array([35.0, 60.0, 95.0]) * rng.uniform(0.7, 1.2)
    radius = math.sqrt(coverage * gh * gw / (n * math.pi * 1.5))
    mask = np.zeros((gh, gw), np.float32)
    for i in range(n):
        cx, cy = centres[i]
        axes = (max(1, round(radius * axes_k[i, 0])), max(1, round(radius * axes_k[i, 1])))
        cv2.ellipse(mask, (round(cx), round(cy)), axes, b_angle[i], 0, 360, 1.0, -1, cv2.LINE_AA)
        for j in range(8):
            dist, a = d_dist[i, j] * radius, d_angle[i, j]
            cv2.circle(mask, (round(cx + dist * math.cos(a)), round(cy + dist * math.sin(a))),
                       max(1, round(d_size[i, j] * radius)), 1.0, -1, cv2.LINE_AA)
    alpha = cv2.resize(cv2.GaussianBlur(mask, (0, 0), 1.5), (w, h), interpolation=cv2.INTER_LINEAR) * 0.95
    want = blend(image, tuple(int(v) for v in np.clip(mud, 0, 255)), np.clip(alpha, 0, 1))
    assert np.array_equal(corrupt(image, "lens_dirt", severity, seed=8), want)


def test_band_is_a_dark_strip_of_the_width_times_the_diagonal():
    image = np.full((50, 80, 3), 200, np.uint8)
    for seed in range(3):
        rng = np.random.default_rng(seed)
        centre = rng.uniform([16, 10], [64, 40])  # [.2, .8] of the width and height
        angle = float(rng.uniform(0.0, 180.0))
        colour = [int(v) for v in rng.integers(0, 60, size=3)]
        diag = math.hypot(80, 50)
        want = image.copy()
        cv2.fillPoly(want, [occlusion._rotated_rect(centre, diag, 0.10 * diag / 2, angle)], colour, cv2.LINE_8, 4)
        assert np.array_equal(corrupt(image, "band", 3, seed=seed), want), seed
        assert max(colour) < 60
