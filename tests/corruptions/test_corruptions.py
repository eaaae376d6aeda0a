"""Corruption types: determinism, shapes, damage growing with severity, channels, size rule, errors."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from rctad.corruptions import FAMILIES, REGISTRY, TYPES, corrupt, resolve
from rctad.corruptions.base import at_working_scale, length_scale, standard_normal
from rctad.corruptions.blur import disk_kernel, line_kernel
from rctad.errors import UserError

OCCLUSION_LIKE = {"patch", "feathered_patch", "lens_dirt", "band"}
PROBABILISTIC = {"frame_lost", "stuck"}


def scene(h: int = 180, w: int = 320, seed: int = 0) -> np.ndarray:
    """A textured, mid-range colour image: gradients, rectangles, lines, fine noise (no 0/255)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    img = np.stack([60 + 100 * xx / w, 70 + 90 * yy / h, 150 - 60 * (xx + yy) / (w + h)], axis=2)
    for _ in range(12):
        x0, y0 = int(rng.integers(0, w - 4)), int(rng.integers(0, h - 4))
        cv2.rectangle(img, (x0, y0), (x0 + int(rng.integers(3, w // 3)), y0 + int(rng.integers(3, h // 3))),
                      [float(v) for v in rng.uniform(40, 210, 3)], -1)
    img += cv2.GaussianBlur(rng.normal(0, 12, (h, w, 3)).astype(np.float32), (0, 0), 0.7)
    return np.clip(img, 25, 230).astype(np.uint8)


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float("inf") if mse == 0 else 10 * np.log10(255.0 ** 2 / mse)


@pytest.fixture(scope="module")
def image():
    return scene()


@pytest.fixture(scope="module")
def previous():
    return scene(seed=7)


def test_registry_covers_the_issue_and_families():
    assert set(FAMILIES) == {"blur", "occlusion", "exposure", "noise", "sensor", "weather", "alignment"}
    assert FAMILIES["alignment"] == ("lag", "extrinsic")
    assert len(TYPES) == 22 and all(TYPES[n] == REGISTRY[n].family for n in TYPES)
    assert resolve("blur") == ["gaussian_blur", "motion_blur", "defocus_blur"]
    assert resolve("all") == list(TYPES)
    assert resolve("fog,blur,fog") == ["fog", "gaussian_blur", "motion_blur", "defocus_blur"]


@pytest.mark.parametrize("name", list(TYPES))
def test_shape_dtype_new_array_input_untouched(name, image, previous):
    before = image.copy()
    out = corrupt(image, name, 3, seed=1, previous=previous)
    assert out.shape == image.shape and out.dtype == np.uint8
    assert out is not image and not np.shares_memory(out, image)
    assert np.array_equal(image, before)


@pytest.mark.parametrize("name", list(TYPES))
def test_same_seed_same_bytes_other_seed_differs(name, image, previous):
    a = corrupt(image, name, 4, seed=3, previous=previous)
    assert a.tobytes() == corrupt(image, name, 4, seed=3, previous=previous).tobytes()
    others = [corrupt(image, name, 4, seed=s, previous=previous) for s in range(4, 12)]
    if REGISTRY[name].random:
        assert any(not np.array_equal(a, o) for o in others)
    else:
        assert all(np.array_equal(a, o) for o in others)


def _damage(name: str, clean: np.ndarray, previous: np.ndarray, severity: int) -> float:
    """The per-type damage measure (larger = more damaged)."""
    if name in PROBABILISTIC:  # fraction of 120 seeds on which the fault fires
        outs = [corrupt(clean, name, severity, seed=s, previous=previous) for s in range(120)]
        return float(np.mean([not np.array_equal(o, clean) for o in outs]))
    out = corrupt(clean, name, severity, seed=5, previous=previous)
    if name in OCCLUSION_LIKE:  # occluded fraction: pixels visibly changed
        return float(np.mean(np.abs(out.astype(int) - clean).max(axis=2) > 12))
    return -psnr(out, clean)  # everything else: PSNR against the clean image falls


@pytest.mark.parametrize("name", [n for n in TYPES if n not in ("camera_crash", "lag")])  # lag: k is a delay (test_alignment)
def test_damage_grows_with_severity(name, image, previous):
    damage = [_damage(name, image, previous, s) for s in range(1, 6)]
    assert all(a < b for a, b in zip(damage, damage[1:])), (name, damage)
    assert damage[0] > (0.0 if name in OCCLUSION_LIKE | PROBABILISTIC else -60.0)


def test_camera_crash_is_black_at_every_severity(image):
    for s in range(1, 6):
        assert not corrupt(image, "camera_crash", s).any()


def test_probabilistic_faults_are_nested_for_one_seed(image, previous):
    for name in PROBABILISTIC:
        for seed in range(40):
            hit = [not np.array_equal(corrupt(image, name, s, seed=seed, previous=previous), image) for s in range(1, 6)]
            assert hit == sorted(hit), (name, seed, hit)


def test_stuck_repeats_previous_or_returns_image_without_one(image, previous):
    outs = {corrupt(image, "stuck", 5, seed=s, previous=previous).tobytes() for s in range(30)}
    assert outs == {image.tobytes(), previous.tobytes()}
    assert all(np.array_equal(corrupt(image, "stuck", 5, seed=s), image) for s in range(30))


@pytest.mark.parametrize("name", [n for n in TYPES if REGISTRY[n].all_channels and n not in PROBABILISTIC])
def test_all_three_channels_are_changed(name, image, previous):
    out = corrupt(image, name, 4, seed=2, previous=previous).astype(int)
    changed = [np.mean(out[..., c] != image[..., c]) for c in range(3)]
    ref = max(changed)
    assert ref > 0 and min(changed) > 0.5 * ref, (name, changed)


@pytest.mark.parametrize("name", ["gaussian_noise", "shot_noise", "impulse_noise", "low_light"])
def test_noise_is_independent_per_channel(name):
    flat = np.full((90, 160, 3), 128, np.uint8)
    out = corrupt(flat, name, 3, seed=0).astype(np.float64)
    d = out - out.reshape(-1, 3).mean(axis=0)  # (H, W, 3) the noise of each channel
    corr = np.corrcoef(d.reshape(-1, 3).T)
    assert np.all(d.reshape(-1, 3).std(axis=0) > 1.0)
    assert np.all(np.abs(corr[np.triu_indices(3, 1)]) < 0.05), corr


def test_standard_normal_moments():
    z = standard_normal(np.random.default_rng(0), (200, 300, 3)).astype(np.float64)
    assert abs(z.mean()) < 0.01 and abs(z.std() - 1) < 0.01
    assert abs(np.mean(np.abs(z) > 2) - 0.0455) < 0.004


def _second_moments(k: np.ndarray) -> tuple[float, float]:
    n = k.shape[0]
    yy, xx = np.mgrid[0:n, 0:n] - n // 2
    return float((k * xx * xx).sum()), float((k * yy * yy).sum())


def test_kernels_have_the_stated_size():
    disk = disk_kernel(6.0)
    assert disk.sum() == pytest.approx(1.0)
    assert sum(_second_moments(disk)) == pytest.approx(36 / 2, rel=0.03)  # uniform disk: r^2 / 2
    along, across = _second_moments(line_kernel(15.0, 0.0))
    assert along == pytest.approx(15 ** 2 / 12, rel=0.05) and across < 0.1  # uniform segment: L^2 / 12
    along, across = _second_moments(line_kernel(15.0, 90.0))
    assert across == pytest.approx(15 ** 2 / 12, rel=0.05) and along < 0.1


@pytest.mark.parametrize("kind", ["gaussian", "motion", "defocus"])
def test_working_scale_matches_full_resolution_filter(kind):
    img = cv2.resize(scene(seed=3), (800, 450), interpolation=cv2.INTER_LINEAR)
    img = cv2.add(img, normal_like(img))
    if kind == "gaussian":
        exact = cv2.GaussianBlur(img, (0, 0), 9.0)
        approx = at_working_scale(img, 6, lambda im: cv2.GaussianBlur(im, (0, 0), np.sqrt(81 - 36 / 4) / 6))
        assert psnr(exact, approx) > 45
    elif kind == "motion":
        exact = cv2.filter2D(img, -1, line_kernel(40.0, 20.0))
        approx = at_working_scale(img, 2, lambda im: cv2.filter2D(im, -1, line_kernel(20.0, 20.0)))
        assert psnr(exact, approx) > 33
    else:
        exact = cv2.filter2D(img, -1, disk_kernel(15.0, 1.0))
        approx = at_working_scale(img, 5, lambda im: cv2.filter2D(im, -1, disk_kernel(3.0, 0.2)))
        assert psnr(exact, approx) > 40


def normal_like(img):
    return np.random.default_rng(1).integers(0, 20, img.shape, dtype=np.uint8)


@pytest.mark.parametrize("name", ["gaussian_blur", "motion_blur", "defocus_blur", "feathered_patch",
                                  "lens_dirt", "band", "fog", "snow"])
def test_size_rule_gives_comparable_strength(name):
    """A 1600x900 and a 704x396 image of one view, corrupted, then compared at 704x396."""
    big = cv2.resize(scene(180, 320, seed=4), (1600, 900), interpolation=cv2.INTER_CUBIC)
    small = cv2.resize(big, (704, 396), interpolation=cv2.INTER_AREA)
    assert length_scale(big) / length_scale(small) == pytest.approx(1600 / 704)
    down = cv2.resize(corrupt(big, name, 3, seed=0), (704, 396), interpolation=cv2.INTER_AREA)
    direct = corrupt(small, name, 3, seed=0)
    if name in OCCLUSION_LIKE:
        frac = [np.mean(np.abs(x.astype(int) - small).max(axis=2) > 12) for x in (down, direct)]
        assert frac[0] == pytest.approx(frac[1], rel=0.35), frac
    else:
        p = [psnr(down, small), psnr(direct, small)]
        assert abs(p[0] - p[1]) < 2.5, p


def test_unknown_names_and_bad_severities_are_rejected_with_the_valid_list(image):
    with pytest.raises(UserError, match="gaussian_blur.*fog"):
        corrupt(image, "gausian_blur", 3)
    with pytest.raises(UserError, match="families: blur, occlusion"):
        resolve("rain")
    for bad in (0, 6, -1, 2.5, "3", True):
        with pytest.raises(UserError, match="1, 2, 3, 4, 5"):
            corrupt(image, "fog", bad)
    with pytest.raises(UserError, match="seed"):
        corrupt(image, "fog", 3, seed=-1)
    with pytest.raises(UserError, match="uint8"):
        corrupt(image.astype(np.float32), "fog", 3)
