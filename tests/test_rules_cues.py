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
