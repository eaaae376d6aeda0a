"""RCA (Section III-B): one test per equation / Algorithm 1 step, on small random tensors."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _rca_images import CORRUPTIONS, corrupt, normalise, street_frame  # noqa: E402

from rctad.config import build_config
from rctad.geometry import BevGrid, make_transform, relative_pose, yaw_to_quat
from rctad.model.rca import (RCA, ChannelAttention, FiloBuffer, FrameContext, MemoryBank, RcaSlot,
                             ReliabilityGate, blend_weight, decay_weight, fusion_weights,
                             instance_update, reliability_fusion, reliability_score, warp_bev)
from rctad.model.rca.cues import clarity_cue, conf_cue, entropy_cue, iou_cue, stability_cue
from rctad.model.params import grid_of, rca_params

ALPHAS = (0.25, 0.30, 0.15, 0.20, 0.10)
C, HW = 8, (16, 16)


def pose(x=0.0, y=0.0, yaw=0.0) -> torch.Tensor:
    return torch.tensor(make_transform(yaw_to_quat(yaw), [x, y, 0.0]), dtype=torch.float64)


# ---- Eq. 2 and Eq. 4 ---------------------------------------------------------------------------
def test_reliability_score_eq2_floats_and_tensors():
    r = reliability_score(0.8, 0.9, 0.2, 0.7, 1.0, ALPHAS)
    assert r == pytest.approx(0.25 * 0.8 + 0.30 * 0.9 + 0.15 * 0.8 + 0.20 * 0.7 + 0.10 * 1.0)
    t = reliability_score(torch.tensor([0.8, 0.0]), torch.tensor([0.9, 0.0]), torch.tensor([0.2, 1.0]),
                          torch.tensor([0.7, 0.0]), torch.tensor([1.0, 0.0]), ALPHAS)
    assert isinstance(t, torch.Tensor) and t[0].item() == pytest.approx(r) and t[1].item() == 0.0
    assert reliability_score(1, 1, 0, 1, 1, ALPHAS) == pytest.approx(1.0)


def test_reliability_score_rejects_bad_alphas_and_cues():
    with pytest.raises(ValueError):
        reliability_score(0.5, 0.5, 0.5, 0.5, 0.5, (0.2, 0.2, 0.2, 0.2, 0.3))
    with pytest.raises(ValueError):
        reliability_score(1.2, 0.5, 0.5, 0.5, 0.5, ALPHAS)
    with pytest.raises(ValueError):
        reliability_score(0.5, 0.5, torch.tensor([0.1, -0.3]), 0.5, 0.5, ALPHAS)


def test_reliability_score_renormalises_missing_cues():
    # IoU (first frame) and S unavailable: the remaining alphas 0.30, 0.15, 0.10 renormalised.
    r = reliability_score(None, 0.9, 0.2, None, 1.0, ALPHAS)
    assert r == pytest.approx((0.30 * 0.9 + 0.15 * 0.8 + 0.10 * 1.0) / 0.55)


def test_blend_weight_eq4():
    assert blend_weight(0.3, 0.9) == pytest.approx(0.25)
    assert blend_weight(0.0, 0.0) == 0.5
    lam = blend_weight(torch.tensor([0.3, 0.5]), torch.tensor([0.9, 0.5]))
    assert torch.allclose(lam, torch.tensor([0.25, 0.5]))


# ---- Warp ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("motion, expect", [((2.0, 0.0, 0.0), (11, 10)),           # forward 2 m
                                            ((0.0, 0.0, math.pi / 2), (10, 6))])   # turn left 90 deg
def test_warp_moves_known_feature_to_known_cell(motion, expect):
    grid = BevGrid(10.0, (20, 20))                           # 1 m cells, centres at -9.5 .. 9.5
    f = torch.zeros(1, 2, 20, 20)
    f[0, :, 13, 10] = torch.tensor([1.0, 2.0])               # x = 3.5, y = 0.5 in the previous ego frame
    prev, cur = pose(), pose(*motion)
    delta = torch.tensor(relative_pose(prev.numpy(), cur.numpy()), dtype=torch.float32)[None]
    out, mask = warp_bev(f, delta, grid, return_mask=True)
    peak = divmod(int(out[0, 0].argmax()), 20)
    assert peak == expect
    assert torch.allclose(out[0, :, expect[0], expect[1]], torch.tensor([1.0, 2.0]), atol=1e-4)
    assert out[0, 0].sum().item() == pytest.approx(1.0, abs=1e-4)
    if motion[0] == 2.0:                                     # the two front rows were never seen
        assert mask[0, 0, -2:].sum() == 0 and mask[0, 0, :-2].min() == 1


# ---- FILO (Eq. 5 and step 4) ---------------------------------------------------------------------
def _feat(v=0.0):
    return torch.full((C, *HW), v)


def test_filo_capacity_evicts_oldest_among_equals():
    buf = FiloBuffer(capacity=3, beta=0.5)
    for i in range(5):
        buf.tick()
        buf.push(_feat(i), 0.5, pose())
        buf.maintain()
        assert len(buf) <= 3
    assert [float(e.feature[0, 0, 0]) for e in buf.entries] == [2.0, 3.0, 4.0]


def test_filo_evicts_least_reliable_among_equally_old():
    buf = FiloBuffer(capacity=2, beta=0.5)
    for i, r in enumerate((0.9, 0.2, 0.6)):
        buf.push(_feat(i), r, pose())
    dropped = buf.evict()
    assert [d.reliability for d in dropped] == [0.2] and len(buf) == 2


def test_filo_promotion_and_decay():
    buf = FiloBuffer(capacity=6, beta=0.5)
    for r in (0.9, 0.3, 0.4):
        buf.push(_feat(), r, pose())
    for _ in range(3):
        buf.tick()
    buf.maintain()                                            # mean R = 0.533
    ages = [e.age for e in buf.entries]
    weights = [e.weight for e in buf.entries]
    assert ages == [0, 3, 3]                                  # the 0.9 entry is promoted (refreshed)
    assert weights[0] == 1.0 and weights[1] == pytest.approx(math.exp(-1.5))
    assert decay_weight(2, 0.5) == pytest.approx(math.exp(-1.0))


# ---- Bank, Eq. 3 and Eq. 6 -----------------------------------------------------------------------
def test_bank_argmax_retrieval_and_capacity():
    bank = MemoryBank(capacity=3)
    for i, r in enumerate((0.7, 0.95, 0.8, 0.9)):
        bank.store(_feat(i), r, pose())
    assert len(bank) == 3 and bank.best().reliability == 0.95
    bank.store(_feat(9), 0.1, pose())                         # the 0.95 frame is now the oldest: leaves
    assert bank.best().reliability == 0.9


def test_gate_and_instance_update_eq6():
    gate = ReliabilityGate()
    with torch.no_grad():
        gate.linear.weight.fill_(2.0)
        gate.linear.bias.fill_(-1.0)
    r = torch.tensor([0.25, 1.0])
    gamma = gate(r)
    assert torch.allclose(gamma, torch.sigmoid(2 * r - 1))
    h, f = torch.ones(2, 3), torch.zeros(2, 3)
    assert torch.allclose(instance_update(h, f, gamma), gamma[:, None].expand(2, 3))
    bank = MemoryBank(2)
    bank.observe([5], torch.full((1, 3), 2.0), torch.tensor([0.25]))
    first = bank.apply_pending(gate)
    assert torch.allclose(first[5], torch.full((3,), 2.0))    # first sight: h = f
    bank.observe([5], torch.zeros(1, 3), torch.tensor([1.0]))
    second = bank.apply_pending(gate)
    assert torch.allclose(second[5], 2.0 * gamma[1].expand(3))
    second[5].sum().backward()
    assert gate.linear.weight.grad is not None and gate.linear.weight.grad.abs() > 0


def test_fusion_weights_eq7_and_channel_attention_eq8():
    R = torch.tensor([0.9, 0.6, 0.3])
    assert torch.allclose(fusion_weights(R), R / 1.8)
    feats = torch.stack([_feat(1.0), _feat(2.0), _feat(4.0)])
    fused = reliability_fusion(feats, R)
    assert torch.allclose(fused, _feat((0.9 * 1 + 0.6 * 2 + 0.3 * 4) / 1.8))
    ca = ChannelAttention(C)
    cur = torch.randn(1, C, *HW)
    assert torch.allclose(ca(cur, cur), cur)                  # empty memory: identity
    other = torch.randn(1, C, *HW)
    out = ca(other, cur)
    a = ca.gate(other, cur)
    assert torch.allclose(out, a * other + (1 - a) * cur)


# ---- cues ----------------------------------------------------------------------------------------
def test_cue_rules_range_and_direction():
    occ = torch.zeros(2, 8, 8)
    occ[:, 2:5, 2:5] = 1.0
    assert iou_cue(occ, occ) == pytest.approx(1.0)
    assert iou_cue(occ, torch.roll(occ, 3, dims=2)) < 0.2
    assert iou_cue(occ, None) is None
    sharp = torch.full((10, 8, 8), -8.0)
    sharp[:, 3, 3] = 8.0
    assert conf_cue(sharp, k=4) > 0.99 and conf_cue(torch.zeros(10, 8, 8), k=4) < 0.01
    assert entropy_cue(torch.zeros(6, 4, 4)) == pytest.approx(1.0)
    assert entropy_cue(torch.full((6, 4, 4), 12.0)) < 1e-3
    tr = torch.tensor([[0.0, 0.0], [10.0, 0.0]])
    assert stability_cue(tr, tr + 0.5, radius=2.0) == 1.0
    assert stability_cue(tr, torch.tensor([[0.3, 0.0], [30.0, 0.0], [40.0, 0.0]]), 2.0) == pytest.approx(1 / 3)
    assert stability_cue(torch.zeros(0, 2), torch.zeros(0, 2), 2.0) == 1.0


def test_clarity_calibration():
    """Clean street-like frames score P_t > tau, every badly corrupted kind < tau."""
    rng = np.random.default_rng(0)
    for i in range(3):
        frame = street_frame(rng, cams=6, hw=(64, 176))
        assert clarity_cue(normalise(frame)) > 0.85
        for kind in CORRUPTIONS:
            assert clarity_cue(normalise(corrupt(frame, kind, seed=i))) < 0.85, kind


# ---- Algorithm 1 ---------------------------------------------------------------------------------
def make_rca(**overrides):
    base = {"model.embed": C, "data.bev_hw": HW, "data.bev_range": 8.0}
    base.update(overrides)
    cfg = build_config("tiny", overrides=base)
    torch.manual_seed(0)
    return RCA(rca_params(cfg), grid_of(cfg), cfg.model.embed), cfg


def cue_fn(bev):
    """Cheap cue head stand-in: channel 0 of the BEV is a segmentation logit (x 8)."""
    return {"seg_logits": bev[:, :1] * 8.0, "heatmap": None, "det_logits": None}


def clean_bev():
    f = -torch.ones(C, *HW)
    f[:, 4:10, 5:12] = 1.0
    return f


def ctx(p=None):
    images = normalise(street_frame(np.random.default_rng(1), cams=2, hw=(48, 128)))
    return FrameContext(images=images, pose=pose() if p is None else p, cue_fn=cue_fn)


def run(rca, slot, f, p=None):
    final, trace = rca(f, slot, ctx(p))
    slot.prev_occ = torch.sigmoid(cue_fn(final.detach()[None])["seg_logits"][0])
    slot.prev_pose = pose() if p is None else p
    return final, trace


def test_first_and_reliable_frames_enter_the_bank_unchanged():
    rca, cfg = make_rca()
    slot = RcaSlot.create(rca_params(cfg))
    f0 = clean_bev()
    _, t0 = run(rca, slot, f0)
    assert t0["route"] == "first" and t0["iou"] is None
    f1 = clean_bev() * 1.01
    _, t1 = run(rca, slot, f1)
    assert t1["route"] == "reliable" and t1["R"] >= cfg.rca.tau and t1["iters"] == 0
    assert torch.equal(slot.bank.frames[-1].feature, f1) and len(slot.buffer) == 0


def test_unreliable_frame_blended_with_eq4_lambda_and_rescored():
    rca, cfg = make_rca(**{"rca.max_iters": 3, "rca.tau": 0.7})
    slot = RcaSlot.create(rca_params(cfg))
    run(rca, slot, clean_bev())
    run(rca, slot, clean_bev())
    best = slot.bank.best()
    bad = torch.zeros(C, *HW)                                  # p = 0.5 everywhere: entropy 1
    prev_occ = slot.prev_occ
    final, tr = run(rca, slot, bad)
    assert tr["R"] < cfg.rca.tau and tr["route"] == "repaired" and 1 <= tr["iters"] <= 3
    lam = blend_weight(tr["R"], best.reliability)
    expect = lam * bad + (1 - lam) * best.feature             # same pose: Warp is the identity
    for r_prev in tr["R_iters"][:-1]:
        lam = blend_weight(r_prev, best.reliability)
        expect = lam * expect + (1 - lam) * best.feature
    assert torch.allclose(slot.bank.frames[-1].feature, expect, atol=1e-5)
    assert slot.bank.frames[-1].reliability == pytest.approx(tr["R_iters"][-1])
    slot.prev_occ = prev_occ                                   # re-score as RCA did, against frame t-1
    rescored = rca.score(rca.cues(expect, slot, ctx()))
    assert tr["R_iters"][-1] == pytest.approx(rescored, abs=1e-6)
    assert tr["R_iters"][-1] >= cfg.rca.tau and len(slot.buffer) == 1    # Eq. 5: pushed


def test_loop_ends_within_kr_then_falls_back_to_warped_best_history():
    rca, cfg = make_rca(**{"rca.max_iters": 2, "rca.tau": 0.999})
    slot = RcaSlot.create(rca_params(cfg))
    run(rca, slot, clean_bev())                                # first: stored regardless of tau
    moved = pose(x=2.0)
    final, tr = run(rca, slot, torch.zeros(C, *HW), moved)
    assert tr["route"] == "fallback" and tr["iters"] == 2 and len(tr["R_iters"]) == 2
    best = slot.bank.frames[0]
    warped = rca.warp_to(best.feature, best.pose, moved)
    assert torch.allclose(slot.bank.frames[-1].feature, warped)
    assert torch.allclose(slot.buffer.entries[-1].feature, warped)


def test_gradients_flow_through_reliable_path_and_ca():
    rca, cfg = make_rca()
    slot = RcaSlot.create(rca_params(cfg))
    run(rca, slot, clean_bev())
    f = clean_bev().requires_grad_(True)
    final, tr = run(rca, slot, f)
    assert tr["route"] == "reliable"
    final.square().sum().backward()
    assert f.grad is not None and f.grad.abs().sum() > 0
    assert all(p.grad is not None for p in rca.channel_attention.parameters())


def test_filo_switch_off_never_pushes():
    rca, cfg = make_rca(**{"rca.filo": False, "rca.tau": 0.999})
    slot = RcaSlot.create(rca_params(cfg))
    run(rca, slot, clean_bev())
    run(rca, slot, torch.zeros(C, *HW))
    assert len(slot.buffer) == 0 and len(slot.bank) == 2


def test_slots_never_mix_and_reset_clears():
    rca, cfg = make_rca(**{"rca.tau": 0.9})
    torch.manual_seed(3)
    seq_a = [clean_bev() + 0.3 * torch.randn(C, *HW) for _ in range(4)]
    seq_b = [torch.randn(C, *HW) for _ in range(4)]
    alone = RcaSlot.create(rca_params(cfg))
    ref = [run(rca, alone, f)[0] for f in seq_a]
    a, b = RcaSlot.create(rca_params(cfg)), RcaSlot.create(rca_params(cfg))
    for i in range(4):
        out_a, _ = run(rca, a, seq_a[i])
        run(rca, b, seq_b[i])
        assert torch.allclose(out_a, ref[i])
    a.reset()
    _, tr = run(rca, a, seq_a[0])
    assert tr["route"] == "first" and len(b.bank) > 0


def test_stage1_training_routes_every_frame_as_reliable_and_eval_runs_algorithm_1():
    rca, cfg = make_rca(**{"rca.max_iters": 2, "rca.tau": 0.999})
    rca.warmup = True                                      # what RCTAD.set_stage(1) sets
    rca.train()
    slot = RcaSlot.create(rca_params(cfg))
    run(rca, slot, clean_bev())
    bad = torch.zeros(C, *HW)
    _, tr = run(rca, slot, bad)
    assert tr["route"] == "warmup" and tr["iters"] == 0 and tr["R"] < cfg.rca.tau
    assert torch.equal(slot.bank.frames[-1].feature, bad) and len(slot.buffer) == 0  # f_t itself, no push
    rca.eval()
    _, tr = run(rca, slot, bad)
    assert tr["route"] == "fallback"
    rca = make_rca(**{"rca.max_iters": 2, "rca.tau": 0.999, "rca.route_in_stage1": True})[0]
    rca.warmup = True
    rca.train()
    _, tr = run(rca, slot, bad)
    assert tr["route"] == "fallback", "route_in_stage1 turns the warm-up off"


def test_cue_calibration_scales_each_cue_to_its_clean_reference():
    from rctad.model.rca.cues import calibrate_cues
    keys = ("iou", "conf", "entropy", "stability", "clarity")
    raw = {"iou": 0.4, "conf": 0.6, "entropy": 0.5, "stability": None, "clarity": 0.9}
    out = calibrate_cues(raw, [0.5, 0.6, 0.3, 0.8, float("nan")], keys)
    assert out["iou"] == pytest.approx(0.8) and out["conf"] == pytest.approx(1.0)
    assert out["entropy"] == pytest.approx(1 - 0.5 / 0.7)       # goodness 0.5 against a clean 0.7
    assert out["stability"] is None and out["clarity"] == 0.9     # missing cue, uncalibrated cue
    assert calibrate_cues({"iou": 0.9}, [0.5], ("iou",))["iou"] == 1.0  # clipped to [0, 1]
    two = calibrate_cues({"iou": 0.5, "entropy": 0.6}, [0.8, 0.2], ("iou", "entropy"), floor=[0.2, 0.9])
    assert two["iou"] == pytest.approx((0.5 - 0.2) / (0.8 - 0.2))          # floor -> 0, reference -> 1
    assert two["entropy"] == pytest.approx(1 - (0.4 - 0.1) / (0.8 - 0.1))   # goodness 1 - H, same map
    dead = calibrate_cues({"stability": 0.0, "entropy": 0.7}, [0.0, 0.7], ("stability", "entropy"), floor=[0.0, 0.7])
    assert dead == {"stability": 1.0, "entropy": 0.0}      # no signal on clean frames: neutral, never a penalty


def test_cue_reference_is_the_low_goodness_quantile_of_clean_frames():
    """train.cue_reference_quantile: the reference of a cue is its q quantile (linear interpolation), of the
    entropy H its 1 - q quantile (goodness 1 - H), so that a share 1 - q of the clean frames scores 1."""
    from rctad.model.rca.cues import calibrate_cues
    from rctad.train.calibrate import goodness_quantile

    values = [0.1 * k for k in range(11)]                      # 0.0 .. 1.0
    assert goodness_quantile(values, "conf", 0.05) == pytest.approx(0.05)
    assert goodness_quantile(values, "conf", 0.5) == pytest.approx(0.5)
    assert goodness_quantile(values, "entropy", 0.05) == pytest.approx(0.95)
    assert math.isnan(goodness_quantile([], "iou", 0.05))
    keys = ("iou", "conf", "entropy", "stability", "clarity")
    conf = [0.60 + 0.01 * k for k in range(21)]                # clean frames 0.60 .. 0.80
    ref = goodness_quantile(conf, "conf", 0.05)                 # 0.61
    scored = [calibrate_cues({"conf": c}, [float("nan"), ref, float("nan"), float("nan"), float("nan")], keys)["conf"]
              for c in conf]
    assert sum(s == 1.0 for s in scored) == 20                 # all but the lowest clean frame
    assert scored[0] == pytest.approx(0.60 / 0.61)


def test_cue_reference_quantile_is_validated():
    from rctad.config import ConfigError, build_config
    for bad in (0.0, 0.6, float("nan")):
        with pytest.raises(ConfigError, match="cue_reference_quantile"):
            build_config("tiny", overrides={"train.cue_reference_quantile": bad})
