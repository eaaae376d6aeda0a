"""The reliability cues' rules pinned by hand-computed cases (issue 21): the documented constants, the
ramps at their ends, soft IoU with its mask and empty case, Conf_t's decisiveness at local maxima, H_t in
bits, S_t's greedy matching with the radius inclusive, the clarity terms at their edges, and the cue
calibration with and without a floor (entropy flipped, no-signal cues neutral). Needs no conftest
(benchmarks/mutation.py runs it with --noconftest)."""
from __future__ import annotations

import math

import pytest
import torch

from rctad.model.rca import cues as Q


def test_documented_constants():
    assert (Q.B_LO, Q.B_HI, Q.SIGMA0, Q.M_LO, Q.M_HI, Q.M_RAMP, Q.CLIP_MAX, Q.STD_OK) == \
        (0.55, 0.78, 0.05, 0.04, 0.90, 0.10, 0.30, 0.06)
    assert Q.IMAGENET_MEAN == (0.485, 0.456, 0.406) and Q.IMAGENET_STD == (0.229, 0.224, 0.225)


def test_ramp():
    assert Q.ramp(torch.tensor([0.0, 1.0, 1.5, 2.0, 3.0]), 1.0, 2.0).tolist() == [0.0, 0.0, 0.5, 1.0, 1.0]


def test_iou_cue():
    occ = torch.tensor([[[1.0, 0.5], [0.0, 0.0]]])  # (1, 2, 2)
    prev = torch.tensor([[[0.5, 0.5], [1.0, 0.0]]])
    assert Q.iou_cue(occ, None) is None
    assert Q.iou_cue(occ, prev) == pytest.approx((0.5 + 0.5) / (1.0 + 0.5 + 1.0))
    mask = torch.tensor([[[1.0, 1.0], [0.0, 1.0]]])  # the cell the warp did not cover is left out
    assert Q.iou_cue(occ, prev, mask) == pytest.approx(1.0 / 1.5)
    assert Q.iou_cue(torch.zeros(1, 2, 2), torch.zeros(1, 2, 2)) == 1.0
    assert Q.occupancy(torch.tensor([0.0])).tolist() == [0.5]


def test_conf_cue_at_local_maxima():
    logits = torch.full((2, 5, 5), -20.0)
    logits[0, 1, 1] = 20.0   # p = 1: decisive
    logits[1, 3, 3] = 0.0    # p = .5: hesitant
    scores, idx = Q.heatmap_peaks(logits, 2)
    assert scores.tolist() == pytest.approx([1.0, 0.5]) and idx.tolist() == [6, 18]
    assert Q.conf_cue(logits, k=2) == pytest.approx(0.5)  # (|2 - 1| + |1 - 1|) / 2
    assert Q.conf_cue(logits, k=1) == pytest.approx(1.0)
    det = torch.tensor([[20.0, -20.0], [-20.0, 0.0], [-20.0, -20.0]])  # per query, the best class
    assert Q.conf_cue(det_logits=det, k=2) == pytest.approx(0.5) and Q.conf_cue() is None
    flat = torch.zeros(1, 3, 3)  # a plateau: every cell is its own local maximum
    assert len(Q.heatmap_peaks(flat, 20)[0]) == 9


def test_entropy_cue_in_bits():
    assert Q.entropy_cue(None) is None
    assert Q.entropy_cue(torch.zeros(2, 3, 3)) == pytest.approx(1.0)
    assert Q.entropy_cue(torch.full((1, 2, 2), 30.0)) == pytest.approx(0.0, abs=1e-4)
    p = 0.9
    want = -(p * math.log(p) + (1 - p) * math.log(1 - p)) / math.log(2)
    assert Q.entropy_cue(torch.full((1, 1, 1), math.log(p / (1 - p)))) == pytest.approx(want, rel=1e-5)


def test_stability_cue():
    t = torch.tensor([[0.0, 0.0], [10.0, 0.0]])
    assert Q.stability_cue(None, t, 1.0) is None and Q.stability_cue(t, None, 1.0) is None
    assert Q.stability_cue(torch.zeros(0, 2), torch.zeros(0, 2), 1.0) == 1.0
    assert Q.stability_cue(t, torch.zeros(0, 2), 1.0) == 0.0
    assert Q.stability_cue(t, torch.tensor([[0.0, 2.0]]), 2.0) == 0.5  # at the radius: matched
    assert Q.stability_cue(t, torch.tensor([[0.0, 2.0]]), 1.99) == 0.0
    # greedy by distance: det 0 is nearest to track 0 (0.5) and near track 1 too; det 1 only to track 1
    det = torch.tensor([[0.5, 0.0], [10.0, 1.0], [30.0, 0.0]])
    assert Q.stability_cue(t, det, 2.0) == pytest.approx(2 / 3)  # matched 2 / max(2, 3)


def test_peak_positions_threshold_inclusive():
    logits = torch.full((1, 2, 2), -20.0)
    logits[0, 0, 1] = 0.0  # p = .5
    cells = torch.arange(8.0).view(2, 2, 2)
    assert Q.peak_positions(logits, 4, 0.5, cells).tolist() == [[2.0, 3.0]]
    assert Q.peak_positions(logits, 4, 0.51, cells).shape == (0, 2)


def normalised(rgb):
    mean = torch.tensor(Q.IMAGENET_MEAN).view(3, 1, 1)
    std = torch.tensor(Q.IMAGENET_STD).view(3, 1, 1)
    return (rgb - mean) / std


def test_denormalise_and_luma():
    rgb = torch.rand(1, 3, 4, 4)
    assert torch.allclose(Q.denormalise(normalised(rgb)), rgb, atol=1e-6)
    assert Q.luma(torch.tensor([1.0, 0.0, 0.0]).view(1, 3, 1, 1)).item() == pytest.approx(0.299)
    assert Q.luma(torch.tensor([0.0, 1.0, 1.0]).view(1, 3, 1, 1)).item() == pytest.approx(0.701)


def test_clarity_terms_at_their_edges():
    grey = normalised(torch.full((1, 3, 8, 8), 0.5))
    terms = Q.clarity_terms(grey)
    assert terms["exposure"].item() == pytest.approx(1.0) and terms["clipping"].item() == 1.0
    assert terms["noise"].item() == pytest.approx(1.0) and terms["contrast"].item() == 0.0
    assert terms["sharpness"].item() == 0.0  # flat: no differences, blur effect 1
    assert Q.clarity_cue(grey.expand(2, 3, 8, 8)) == 0.0
    dark = Q.clarity_terms(normalised(torch.full((1, 3, 4, 4), 0.09)))["exposure"].item()
    assert dark == pytest.approx(0.5, abs=1e-4)  # mean .09: half-way up M_LO .. M_LO + M_RAMP
    bright = Q.clarity_terms(normalised(torch.full((1, 3, 4, 4), 0.85)))["exposure"].item()
    assert bright == pytest.approx(0.5, abs=1e-4)  # half-way down M_HI - M_RAMP .. M_HI
    black = Q.clarity_terms(normalised(torch.zeros(1, 3, 4, 4)))
    assert black["clipping"].item() == 0.0 and black["exposure"].item() == 0.0
    checker = (torch.arange(64).view(8, 8) + torch.arange(8).view(8, 1)) % 2  # sharp, contrasty
    sharp = Q.clarity_terms(normalised(checker.float().expand(1, 3, 8, 8) * 0.4 + 0.3))
    assert sharp["sharpness"].item() == 1.0 and sharp["contrast"].item() == 1.0


def test_noise_sigma_of_a_plane_is_zero_and_scales():
    ramp_img = torch.linspace(0, 1, 16).view(1, 1, 4, 4)
    assert Q.noise_sigma(ramp_img).item() == pytest.approx(0.0, abs=1e-6)  # the mask cancels planes
    spike = torch.zeros(1, 1, 3, 3)
    spike[0, 0, 1, 1] = 1.0
    assert Q.noise_sigma(spike).item() == pytest.approx(math.sqrt(math.pi / 2) * 4 / 6)


def test_calibrate_cues():
    keys = ("iou", "entropy", "stability")
    cues = {"iou": 0.45, "entropy": 0.6, "stability": 0.2, "conf": 0.3}
    out = Q.calibrate_cues(cues, [0.9, 0.2, 0.0], keys)  # no floor: g / g_ref
    assert out["iou"] == pytest.approx(0.5) and out["entropy"] == pytest.approx(1 - 0.4 / 0.8)
    assert out["stability"] == 1.0 and out["conf"] == 0.3  # no signal: neutral; uncalibrated key untouched
    floored = Q.calibrate_cues(cues, [0.9, 0.2, 0.5], keys, floor=[0.3, 0.8, 0.1])
    assert floored["iou"] == pytest.approx((0.45 - 0.3) / 0.6)
    assert floored["entropy"] == pytest.approx(1 - (0.4 - 0.2) / (0.8 - 0.2))
    assert floored["stability"] == pytest.approx(0.25)
    above = Q.calibrate_cues({"iou": 0.45}, [0.5], ("iou",), floor=[0.6])  # floor not below: ignored
    assert above["iou"] == pytest.approx(0.9)
    assert Q.calibrate_cues({"iou": 0.95}, [0.9], ("iou",))["iou"] == 1.0
    assert Q.calibrate_cues({"iou": 0.1}, [0.9], ("iou",), floor=[0.5])["iou"] == 0.0
    assert Q.calibrate_cues({"iou": 0.4}, [math.nan], ("iou",))["iou"] == 0.4
    assert Q.calibrate_cues({"iou": None}, [0.9], ("iou",))["iou"] is None
    assert Q.calibrate_cues({"entropy": 0.5}, [1.0], ("entropy",))["entropy"] == 0.0  # g_ref 0: neutral


def test_iou_cue_empty_threshold_and_every_class():
    half = torch.tensor([[[0.5]]])
    assert Q.iou_cue(half, torch.tensor([[[0.25]]])) == pytest.approx(0.5)  # a union of 0.5 is not "empty"
    assert Q.iou_cue(torch.full((1, 1, 1), 1e-7), torch.zeros(1, 1, 1)) == 1.0  # union <= 1e-6: both empty
    occ = torch.tensor([[[1.0]], [[0.0]], [[0.5]]])  # (3, 1, 1): every class counts, without a mask
    assert Q.iou_cue(occ, torch.tensor([[[0.5]], [[1.0]], [[0.5]]])) == pytest.approx(1.0 / 2.5)


def test_conf_cue_defaults_rules_and_query_count():
    logits = torch.full((1, 12, 12), -20.0)
    for n in range(11):  # 11 separated peaks: 10 decisive (p = 1), the 11th hesitant (p = .5)
        logits[0, 2 * (n // 6), 2 * (n % 6)] = 20.0 if n < 10 else 0.0
    assert Q.conf_cue(logits) == pytest.approx(1.0)  # k = 10 by default
    assert Q.conf_cue(logits, k=11) == pytest.approx(10 / 11)
    assert Q.conf_cue(logits, k=11, rule="mean") == pytest.approx(10.5 / 11)
    det = torch.tensor([[20.0, -20.0], [-20.0, 0.0], [-20.0, -20.0]])  # 3 queries, 2 classes
    assert Q.conf_cue(det_logits=det, k=5) == pytest.approx(2 / 3)  # all three queries: |1|, |0|, |-1|
    with pytest.raises(ValueError, match="conf_cue rule"):
        Q.conf_cue(logits, rule="max")


def test_denormalise_clamps_to_the_unit_range():
    out = Q.denormalise(normalised(torch.tensor([1.5, -0.5, 0.25]).view(3, 1, 1).expand(3, 2, 2)))
    assert out[:, 0, 0].tolist() == pytest.approx([1.0, 0.0, 0.25])


def with_gray(monkeypatch, gray):
    """clarity_terms of an image whose luma is `gray` (N, 1, H, W) exactly."""
    monkeypatch.setattr(Q, "luma", lambda rgb: gray)
    return Q.clarity_terms(torch.zeros(gray.shape[0], 3, *gray.shape[2:]))


def rows3(values):
    """(1, 1, 3, W) luma: the row repeated three times (the noise estimate needs 3 x 3 at least)."""
    return torch.tensor(values, dtype=torch.float32).view(1, 1, 1, -1).expand(1, 1, 3, len(values)).contiguous()


def test_clipping_levels_are_inclusive_at_2_and_253_of_255(monkeypatch):
    """Clipped: luma <= 2/255 or >= 253/255; the fraction of clipped pixels ramps to 0 at CLIP_MAX.
    2/256 < .00783 < 2/255 < .00786 < 2/254 and 253/256 < .9920 < 253/255 < .9922 < 253/254."""
    few = with_gray(monkeypatch, rows3([2 / 255] + [0.5] * 9))  # exactly 2/255: clipped
    assert few["clipping"].item() == pytest.approx(1.0 - 0.1 / 0.3)
    top = with_gray(monkeypatch, rows3([253 / 255] + [0.5] * 9))  # exactly 253/255: clipped
    assert top["clipping"].item() == pytest.approx(1.0 - 0.1 / 0.3)
    near = with_gray(monkeypatch, rows3([0.00783, 0.00786, 0.9920, 0.9922] + [0.5] * 6))
    assert near["clipping"].item() == pytest.approx(1.0 - 0.2 / 0.3)  # .00783 and .9922 only


def test_noise_term_is_a_fourth_power_falloff(monkeypatch):
    """A 3x3 luma with a centre spike of height a: Immerkaer's response 4a at one place, sigma =
    sqrt(pi / 2) * 4a / 6; a chosen so that sigma = 2 * SIGMA0: noise term 1 / (1 + 2^4)."""
    a = 2 * Q.SIGMA0 * 6 / (4 * math.sqrt(math.pi / 2))
    gray = torch.full((1, 1, 3, 3), 0.5)
    gray[0, 0, 1, 1] += a
    assert with_gray(monkeypatch, gray)["noise"].item() == pytest.approx(1 / 17, rel=1e-5)
    gray = torch.full((1, 1, 3, 3), 0.5)
    gray[0, 0, 1, 1] += a / 2  # sigma = SIGMA0: the term is one half
    assert with_gray(monkeypatch, gray)["noise"].item() == pytest.approx(0.5, rel=1e-5)


def test_contrast_term_ramps_to_std_ok(monkeypatch):
    """Nine pixels 0.5 +/- d (two each) and 0.5 (five): unbiased std d / sqrt(2); d = STD_OK gives 1 / sqrt(2)."""
    d = Q.STD_OK
    gray = torch.tensor([[0.5 - d, 0.5, 0.5 + d], [0.5, 0.5, 0.5], [0.5 + d, 0.5, 0.5 - d]]).view(1, 1, 3, 3)
    assert with_gray(monkeypatch, gray)["contrast"].item() == pytest.approx(1 / math.sqrt(2), rel=1e-5)


def blur_oracle(g):
    """Crete-Roffet blur effect of a 2-D list by loops: the 9-tap box mean over the pixels inside the image
    (no padding counted), per direction 1 - sum(max(0, |dF| - |dB|)) / sum(|dF|), the larger of the two."""
    h, w = len(g), len(g[0])

    def box(i, j, di, dj):
        vals = [g[i + k * di][j + k * dj] for k in range(-4, 5) if 0 <= i + k * di < h and 0 <= j + k * dj < w]
        return sum(vals) / len(vals)

    out = []
    for di, dj in ((1, 0), (0, 1)):
        s_f = s_v = 0.0
        for i in range(h - di):
            for j in range(w - dj):
                d_f = abs(g[i + di][j + dj] - g[i][j])
                d_b = abs(box(i + di, j + dj, di, dj) - box(i, j, di, dj))
                s_f, s_v = s_f + d_f, s_v + max(0.0, d_f - d_b)
        out.append((s_f - s_v) / s_f if s_f > 1e-8 else 1.0)
    return max(out)


def test_blur_effect_against_a_loop_oracle():
    g = torch.rand(2, 1, 6, 11, generator=torch.Generator().manual_seed(3))
    got = Q.blur_effect(g)
    for n in range(2):
        assert got[n].item() == pytest.approx(blur_oracle(g[n, 0].tolist()), rel=1e-5)
    edge = torch.zeros(1, 1, 6, 6)
    edge[..., 3:] = 1.0  # a step along x only: the y measure sees no differences and reads 1
    assert Q.blur_effect(edge).item() == 1.0


def test_entropy_where_the_sigmoid_reaches_zero_and_contrast_per_image(monkeypatch):
    """sigmoid(-200) is 0 in float32: the clamp to [1e-6, 1 - 1e-6] keeps H_t finite (about 2e-5 bits);
    the contrast term is the std of each image, not of the batch."""
    assert Q.entropy_cue(torch.full((1, 2, 2), -200.0)) == pytest.approx(0.0, abs=1e-4)
    d = Q.STD_OK
    one = torch.tensor([[0.5 - d, 0.5, 0.5 + d], [0.5, 0.5, 0.5], [0.5 + d, 0.5, 0.5 - d]])
    gray = torch.stack([one, torch.full((3, 3), 0.5)]).view(2, 1, 3, 3)  # contrasty, flat
    assert with_gray(monkeypatch, gray)["contrast"].tolist() == pytest.approx([1 / math.sqrt(2), 0.0], rel=1e-5)
