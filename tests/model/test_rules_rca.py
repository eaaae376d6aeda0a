"""RCA's rules pinned by hand-computed cases (issue 21): Eq. 2 with every cue weighted separately and
the renormalisation of missing cues, the cue and alpha bounds on both sides of their tolerance, Eq. 4's
blend weight and its zero case, the FILO buffer's eviction order (retention, then age, then position),
promotion strictly above the mean, decay weights, and Eq. 7's weights. Needs no conftest
(benchmarks/mutation.py runs it with --noconftest)."""
from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from rctad.model.rca import filo, fusion
from rctad.geometry import BevGrid
from rctad.model.rca.bank import MemoryBank, ReliabilityGate
from rctad.model.rca.warp import warp_bev
from rctad.model.rca.score import blend_weight, reliability_score

ALPHAS = (0.1, 0.2, 0.3, 0.15, 0.25)


def test_eq2_weights_each_cue_and_inverts_entropy():
    r = reliability_score(0.9, 0.5, 0.2, 0.4, 0.6, ALPHAS)
    assert r == pytest.approx(0.1 * 0.9 + 0.2 * 0.5 + 0.3 * 0.8 + 0.15 * 0.4 + 0.25 * 0.6)
    t = reliability_score(torch.tensor([0.9, 0.0]), 0.5, torch.tensor([0.2, 1.0]), 0.4, 0.6, ALPHAS)
    assert t.tolist() == pytest.approx([r, 0.2 * 0.5 + 0.15 * 0.4 + 0.25 * 0.6])


def test_missing_cues_renormalise():
    # iou and conf missing: weights .3, .15, .25 over .7
    r = reliability_score(None, None, 0.5, 1.0, 0.0, ALPHAS)
    assert r == pytest.approx((0.3 * 0.5 + 0.15 * 1.0) / 0.7)
    assert reliability_score(None, None, None, None, 0.4, ALPHAS) == pytest.approx(0.4)
    with pytest.raises(ValueError, match="at least one cue"):
        reliability_score(None, None, None, None, None, ALPHAS)
    with pytest.raises(ValueError, match="alpha 0"):
        reliability_score(0.5, None, None, None, None, (0.0, 0.2, 0.3, 0.25, 0.25))
    assert reliability_score(None, 0.5, None, None, None, (0.0, 1.0, 0.0, 0.0, 0.0)) == 0.5


def test_alpha_and_cue_bounds():
    ok = (0.2,) * 5
    assert reliability_score(1.0 + 1e-7, 1.0, 0.0, 1.0, 1.0, ok) == 1.0  # within tolerance, clamped
    assert reliability_score(-1e-7, 0.0, 1.0, 0.0, 0.0, ok) == 0.0
    lo = reliability_score(torch.tensor([-1e-7]), 0.0, 1.0, 0.0, 0.0, ok)  # tensors are clamped alike
    hi = reliability_score(torch.tensor([1.0 + 1e-7]), 1.0, 0.0, 1.0, 1.0, ok)
    assert lo.tolist() == [0.0] and hi.tolist() == [1.0]
    for bad in (1.0 + 1e-5, -1e-5, math.nan):
        with pytest.raises(ValueError, match="must lie in"):
            reliability_score(bad, 0.5, 0.5, 0.5, 0.5, ok)
    with pytest.raises(ValueError, match="must lie in"):
        reliability_score(torch.tensor([0.5, 1.1]), 0.5, 0.5, 0.5, 0.5, ok)
    assert reliability_score(torch.zeros(0), 0.5, 0.5, 0.5, 0.5, ok).numel() == 0
    assert reliability_score(0.5, 0.5, 0.5, 0.5, 0.5, (0.2, 0.2, 0.2, 0.2, 0.2 + 5e-7)) == pytest.approx(0.5)
    for bad in ((0.2, 0.2, 0.2, 0.2, 0.2 + 5e-6), (0.25,) * 4, (-0.1, 0.3, 0.3, 0.25, 0.25)):
        with pytest.raises(ValueError, match="alphas"):
            reliability_score(0.5, 0.5, 0.5, 0.5, 0.5, bad)
    assert reliability_score(0.5, 0.5, 0.5, 0.5, 0.5, (0.0, 0.0, 0.0, 0.0, 1.0)) == 0.5


def test_eq4_blend_weight():
    assert blend_weight(0.3, 0.1) == pytest.approx(0.75)
    assert blend_weight(0.0, 0.0) == 0.5 and blend_weight(0.0, 0.5) == 0.0 and blend_weight(0.5, 0.0) == 1.0
    assert blend_weight(1e-9, 0.0) == 0.5 and blend_weight(1e-8, 0.0) == 0.5  # at or below eps: no evidence
    assert blend_weight(2e-8, 0.0) == 1.0
    with pytest.raises(ValueError):
        blend_weight(-0.1, 0.5)
    with pytest.raises(ValueError):
        blend_weight(0.5, -0.1)
    t = blend_weight(torch.tensor([0.3, 0.0, 1e-9]), torch.tensor([0.1, 0.0, 0.0]))
    assert t.tolist() == pytest.approx([0.75, 0.5, 0.5])
    assert blend_weight(0.3, torch.tensor(0.1)).item() == pytest.approx(0.75)


def buf(capacity=2, beta=0.5):
    return filo.FiloBuffer(capacity, beta)


def push(b, r, age=0):
    e = b.push(torch.zeros(1, 1, 1, requires_grad=True) * 1.0, r, torch.eye(4))
    e.age = age
    return e


def test_decay_weight_and_tick():
    assert filo.decay_weight(2, 0.5) == pytest.approx(math.exp(-1.0))
    b = buf()
    e = push(b, 0.5)
    assert not e.feature.requires_grad and e.weight == 1.0 and e.age == 0
    b.tick()
    b.tick()
    assert e.age == 2 and e.weight == pytest.approx(math.exp(-1.0))
    assert b.retention(e) == pytest.approx(0.5 * math.exp(-1.0))
    with pytest.raises(ValueError):
        filo.FiloBuffer(0, 0.5)
    assert len(filo.FiloBuffer(1, 0.5)) == 0


def test_a_pushed_entry_starts_at_age_zero_and_competes_at_its_full_reliability():
    b = buf(capacity=1, beta=0.5)
    old = push(b, 0.6, age=1)                                   # retention 0.6 e^-0.5 = 0.364
    new = b.push(torch.zeros(1, 1, 1), 0.55, torch.eye(4))      # age 0 (not set by the helper)
    assert (new.age, new.weight) == (0, 1.0) and b.retention(new) == pytest.approx(0.55)
    assert b.evict() == [old]                                   # at age 1 it would go (0.334 < 0.364)
    b = buf(capacity=1, beta=0.5)
    old = push(b, 0.9, age=1)                                   # 0.546
    new = b.push(torch.zeros(1, 1, 1), 0.5, torch.eye(4))
    assert b.evict() == [new]                                   # at age -1 it would stay (0.824)


def test_eviction_order():
    b = buf(capacity=2, beta=0.0)  # retention = reliability
    low, mid, high = push(b, 0.2), push(b, 0.5), push(b, 0.9)
    assert b.evict() == [low] and b.entries == [mid, high]
    assert b.evict() == []  # at capacity: nothing dropped
    b = buf(capacity=1, beta=0.0)  # equal retention: the oldest goes, then the first
    young, old = push(b, 0.5, age=1), push(b, 0.5, age=3)
    assert b.evict() == [old] and b.entries == [young]
    b = buf(capacity=1, beta=0.0)
    first, second = push(b, 0.5, age=2), push(b, 0.5, age=2)
    assert b.evict() == [first]
    b = buf(capacity=1, beta=1.0)  # decay decides: 0.9 e^-3 < 0.3
    stale, fresh = push(b, 0.9, age=3), push(b, 0.3, age=0)
    assert b.evict() == [stale]


def test_promotion_strictly_above_mean():
    b = buf(capacity=5, beta=0.5)
    a, m, c = push(b, 0.2, age=2), push(b, 0.5, age=2), push(b, 0.8, age=2)  # mean 0.5
    b.promote_and_decay()
    assert (c.age, c.weight) == (0, 1.0)
    assert m.age == 2 and m.weight == pytest.approx(math.exp(-1.0))  # equal to the mean: not promoted
    assert a.age == 2 and a.weight == pytest.approx(math.exp(-1.0))
    b = buf(capacity=1, beta=0.5)
    lo, hi = push(b, 0.1, age=1), push(b, 0.7, age=4)
    assert b.maintain() == [lo] and (hi.age, hi.weight) == (4, pytest.approx(math.exp(-2.0)))  # alone: = mean
    buf().promote_and_decay()  # empty: no error
    b.reset()
    assert len(b) == 0


def test_detach_in_place():
    b = buf()
    e = push(b, 0.5)
    e.feature = torch.ones(1, requires_grad=True) * 2.0
    b.detach_()
    assert not e.feature.requires_grad


def test_eq7_weights_and_fusion():
    w = fusion.fusion_weights(torch.tensor([1.0, 3.0]))
    assert w.tolist() == [0.25, 0.75]
    assert fusion.fusion_weights(torch.zeros(4)).tolist() == [0.25] * 4
    assert fusion.fusion_weights(torch.tensor([1e-9, 0.0])).tolist() == [0.5, 0.5]
    assert fusion.fusion_weights(torch.tensor([1e-8, 0.0], dtype=torch.float64)).tolist() == [0.5, 0.5]  # = eps
    assert fusion.fusion_weights(torch.tensor([2e-8, 0.0])).tolist() == [1.0, 0.0]
    feats = torch.stack([torch.full((1, 1, 2), 2.0), torch.full((1, 1, 2), 6.0)])  # (2, 1, 1, 2)
    assert fusion.reliability_fusion(feats, torch.tensor([1.0, 3.0])).tolist() == [[[5.0, 5.0]]]


def test_channel_attention_gate_and_identity():
    torch.manual_seed(0)
    ca = fusion.ChannelAttention(8, reduction=4)
    assert ca.mlp[0].in_features == 16 and ca.mlp[0].out_features == 4 and ca.mlp[2].out_features == 8
    assert fusion.ChannelAttention(32, reduction=4).mlp[0].out_features == 8
    assert fusion.ChannelAttention(40).mlp[0].out_features == 10  # reduction 4 by default
    assert fusion.ChannelAttention(12, reduction=4).mlp[0].out_features == 4  # at least 4 hidden units
    cur = torch.randn(2, 8, 3, 3)
    assert torch.allclose(ca(cur, cur), cur, rtol=0, atol=1e-6)  # empty memory: f_t (to rounding)
    fused = torch.randn(2, 8, 3, 3)
    a = ca.gate(fused, cur)
    assert a.shape == (2, 8, 1, 1) and ((a > 0) & (a < 1)).all()
    assert torch.allclose(ca(fused, cur), a * fused + (1 - a) * cur)
    squeeze = torch.cat([fused.mean(dim=(2, 3)), (fused - cur).abs().mean(dim=(2, 3))], dim=1)
    assert torch.allclose(a[:, :, 0, 0], torch.sigmoid(ca.mlp(squeeze)))


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.lists(st.one_of(st.none(), st.floats(0, 1)), min_size=5, max_size=5).filter(lambda c: any(x is not None for x in c)),
       st.lists(st.floats(0.01, 1), min_size=5, max_size=5),
       st.lists(st.tuples(st.floats(0, 1), st.integers(0, 6)), min_size=1, max_size=8), st.integers(1, 4))
def test_eq2_in_unit_interval_and_the_buffer_never_exceeds_k(cues, raw, entries, capacity):
    alphas = [a / sum(raw) for a in raw]
    alphas[-1] = 1.0 - sum(alphas[:-1])
    present = [(a, (1 - c) if i == 2 else c) for i, (a, c) in enumerate(zip(alphas, cues)) if c is not None]
    want = sum(a * v for a, v in present) / sum(a for a, _ in present)
    assert reliability_score(*cues, alphas) == pytest.approx(min(max(want, 0.0), 1.0), abs=1e-9)
    b = buf(capacity=capacity, beta=0.3)
    for r, age in entries:
        push(b, r, age)
    before = sorted(b.retention(e) for e in b.entries)
    dropped = b.evict()
    assert len(b) == min(capacity, len(entries)) and len(dropped) == len(entries) - len(b)
    assert sorted(b.retention(e) for e in b.entries) == pytest.approx(before[len(dropped):])  # the highest kept
    b.promote_and_decay()
    assert all(e.weight == (1.0 if e.age == 0 else pytest.approx(math.exp(-0.3 * e.age))) for e in b.entries)


# ---- the memory bank (bank.py: Eq. 3 frames, Eq. 6 instances) ------------------------------------
def test_bank_frames_start_at_age_zero_and_age_by_one_per_tick():
    bank = MemoryBank(2)
    frame = bank.store(torch.zeros(1, 2, 2), 0.9, torch.eye(4, dtype=torch.float64))
    assert frame.age == 0                        # Eq. 7's decay of a member reads this age
    bank.tick()
    bank.tick()
    assert frame.age == 2
    assert MemoryBank(1).capacity == 1
    with pytest.raises(ValueError, match="capacity must be >= 1"):
        MemoryBank(0)


def test_instance_id_zero_is_observed_and_negative_ids_are_not():
    bank = MemoryBank(2)
    bank.observe([0, -1, 3], torch.arange(9.0).reshape(3, 3), torch.tensor([0.5, 0.5, 0.5]))
    assert sorted(bank.pending) == [0, 3]


def test_gate_keeps_the_shape_of_any_reliability_tensor():
    gate = ReliabilityGate()
    with torch.no_grad():
        gate.linear.weight.fill_(2.0)
        gate.linear.bias.fill_(-1.0)
    r = torch.tensor([[0.0, 0.5, 1.0], [0.25, 0.75, 0.1]])            # (2, 3) -> (2, 3)
    gamma = gate(r)
    assert gamma.shape == (2, 3) and torch.allclose(gamma, torch.sigmoid(2 * r - 1))


def test_warp_mask_is_one_channel_and_marks_the_cells_the_previous_grid_covered():
    grid = BevGrid(2.0, (4, 4))                                   # 1 m cells, centres at -1.5 .. 1.5
    f = torch.arange(32.0).reshape(1, 2, 4, 4)
    shift = torch.eye(4)[None].clone()
    shift[0, 0, 3] = 2.0                                           # the ego moved 2 m back: p_cur = p_prev + 2 along x
    out, mask = warp_bev(f, shift, grid, return_mask=True)
    assert mask.shape == (1, 1, 4, 4) and out.shape == f.shape
    assert mask[0, 0, :2].eq(0).all() and mask[0, 0, 2:].eq(1).all()       # rows x = -1.5, -0.5 came from outside
    assert torch.equal(out[0, :, 2:], f[0, :, :2])                         # row x = 0.5 was the previous row x = -1.5


# ---- Algorithm 1's helpers (module.py) --------------------------------------------------------------
def _rca(bev_hw, bev_range=8.0):
    from rctad.config import build_config
    from rctad.model.params import grid_of, rca_params
    from rctad.model.rca import RCA
    cfg = build_config("tiny", overrides={"model.embed": 4, "data.bev_hw": bev_hw, "data.bev_range": bev_range})
    torch.manual_seed(0)
    return RCA(rca_params(cfg), grid_of(cfg), cfg.model.embed), cfg


def test_stability_match_radius_is_two_metres_or_one_and_a_half_cells():
    assert _rca((16, 16))[0].match_radius == 2.0                  # 1 m cells: the 2 m floor
    assert _rca((4, 4))[0].match_radius == 6.0                    # 4 m cells: 1.5 cells


def test_blend_of_cached_cue_inputs_is_eq4_for_tensors_and_dicts():
    from rctad.model.rca import RCA
    a, b = torch.tensor([4.0]), torch.tensor([8.0])
    assert RCA.blend_pre(0.25, a, b).tolist() == [7.0]
    assert RCA.blend_pre(0.25, {"x": a, "y": b}, {"x": b, "y": a})["x"].tolist() == [7.0]
    assert RCA.blend_pre(0.25, {"x": a, "y": b}, {"x": b, "y": a})["y"].tolist() == [5.0]


def test_warp_to_the_same_pose_returns_the_feature_and_a_full_one_channel_mask():
    rca, _ = _rca((4, 4))
    f = torch.arange(64.0).reshape(4, 4, 4)
    pose = torch.eye(4, dtype=torch.float64)
    warped, mask = rca.warp_to(f, pose, pose, with_mask=True)
    assert torch.equal(warped, f) and mask.shape == (1, 4, 4) and mask.eq(1).all()
    assert torch.equal(rca.warp_to(f, pose, pose), f)


def test_cues_without_a_heatmap_take_conf_from_the_queries_and_leave_stability_out():
    from rctad.model.rca import RcaSlot
    from rctad.model.rca.module import FrameContext
    from rctad.model.params import rca_params
    rca, cfg = _rca((4, 4))
    logits = torch.full((1, 5, 10), -30.0)
    logits[0, 0, 2] = 30.0                                        # one query certain, four certain of nothing
    heads = lambda bev: {"seg_logits": bev[:, :1], "heatmap": None, "det_logits": logits}   # noqa: E731
    ctx = FrameContext(images=torch.zeros(1, 3, 8, 8), pose=torch.eye(4, dtype=torch.float64), cue_fn=heads,
                       track_xy=torch.zeros(1, 2), clarity=0.5)
    cues = rca.cues(torch.zeros(4, 4, 4), RcaSlot.create(rca_params(cfg)), ctx)
    assert cues["stability"] is None and cues["conf"] == pytest.approx(1.0)   # |2p - 1| = 1 at every top query


def test_bank_frames_enter_the_eq7_aggregate():
    from rctad.model.rca import RcaSlot
    from rctad.model.rca.module import FrameContext
    from rctad.model.params import rca_params
    rca, cfg = _rca((4, 4))
    pose = torch.eye(4, dtype=torch.float64)
    ctx = FrameContext(images=torch.zeros(1, 3, 8, 8), pose=pose, cue_fn=lambda bev: {})
    f = torch.ones(4, 4, 4)
    empty = RcaSlot.create(rca_params(cfg))
    with_bank = RcaSlot.create(rca_params(cfg))
    with_bank.bank.store(torch.full((4, 4, 4), 3.0), 0.5, pose)
    with torch.no_grad():
        alone, fused = rca.aggregate(f, 0.5, empty, ctx), rca.aggregate(f, 0.5, with_bank, ctx)
        expect = rca.channel_attention(torch.full((1, 4, 4, 4), 2.0), f[None])[0]   # equal weights: (1 + 3) / 2
    assert not torch.allclose(alone, fused) and torch.allclose(fused, expect, atol=1e-6)
