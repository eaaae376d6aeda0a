"""The assembled RCTAD model: end-to-end gradients, stream state, switches (tiny random batches)."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _model_batches import frame_batch, tiny_cfg  # noqa: E402

from rctad.model import RCTAD, build_model

LOW_THR = {"model.track_new_threshold": 0.001}    # untrained scores are ~0.01: let tracks form


def run_frames(model, cfg, frames=3, b=2, seed=0, **kw):
    state = model.init_state(b)
    outs = []
    for t in range(frames):
        batch = frame_batch(cfg, b, t, seed=seed, **kw)
        out, state = model(batch, state)
        outs.append((batch, out))
    return outs, state


def test_forward_backward_every_parameter_gets_a_gradient():
    cfg = tiny_cfg(**LOW_THR)
    torch.manual_seed(0)
    model = build_model(cfg).train()
    outs, _ = run_frames(model, cfg, frames=3)
    batch, out = outs[-1]
    losses = model.loss(out, batch)
    assert torch.isfinite(losses["total"])
    assert {"det", "det_heatmap", "seg", "map", "plan", "motion", "mem"} <= set(losses)
    losses["total"].backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or p.grad.abs().sum() == 0]
    assert missing == []
    assert out["plan"].shape == (2, 3, cfg.data.plan_steps, 2)
    assert torch.equal(out["plan_selected"], out["plan"][torch.arange(2), batch["command"]])
    assert len(out["reliability"]) == 2
    assert set(out["reliability"][0]) >= {"iou", "conf", "entropy", "stability", "clarity", "R", "route", "iters"}


def test_build_model_from_preset_name():
    assert isinstance(build_model("tiny"), RCTAD)


def test_two_streams_never_mix_and_scene_boundary_resets():
    cfg = tiny_cfg(**LOW_THR)
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    with torch.no_grad():
        state2, state1 = model.init_state(2), model.init_state(1)
        for t in range(3):
            b2 = frame_batch(cfg, 2, t, seed=1)
            b1 = {k: (v[:1] if torch.is_tensor(v) or isinstance(v, list) else v) for k, v in b2.items()}
            o2, state2 = model(b2, state2)
            o1, state1 = model(b1, state1)
            assert torch.allclose(o2["plan"][0], o1["plan"][0], atol=1e-4)
            assert torch.allclose(o2["bev"][0], o1["bev"][0], atol=1e-4)
            assert o2["reliability"][0]["route"] == o1["reliability"][0]["route"]
        assert len(state2.slots[0].rca.bank) == 3
        b = frame_batch(cfg, 2, 3, seed=1, first=[True, False])
        out, state2 = model(b, state2)
    assert out["reliability"][0]["route"] == "first" and out["reliability"][1]["route"] != "first"
    assert len(state2.slots[0].rca.bank) == 1 and len(state2.slots[1].rca.bank) == min(4, cfg.rca.bank_size)
    assert state2.slots[0].frames == 1 and state2.slots[1].frames == 4


def test_mem_loss_on_reliable_history_only():
    cfg = tiny_cfg(**{"rca.tau": 0.0})               # every frame reliable
    torch.manual_seed(0)
    model = build_model(cfg).train()
    outs, _ = run_frames(model, cfg, frames=2)
    assert model.loss(outs[0][1], outs[0][0])["mem"].item() == 0.0
    assert model.loss(outs[1][1], outs[1][0])["mem"].item() > 0.0
    cfg = tiny_cfg(**{"rca.tau": 1.0, "rca.max_iters": 1})   # nothing reliable: no L_mem target
    model = build_model(cfg).train()
    outs, _ = run_frames(model, cfg, frames=2)
    assert outs[1][1]["mem_mask"].sum() == 0


def test_ego_future_is_never_an_input():
    cfg = tiny_cfg()
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    batch = frame_batch(cfg, 2, 0)
    with torch.no_grad():
        a, _ = model(batch, model.init_state(2))
        b, _ = model(dict(batch, ego_future=batch["ego_future"] * 10 + 3), model.init_state(2))
    assert torch.equal(a["plan"], b["plan"])


# ---- switches: each changes what it claims and nothing else ---------------------------------------
def _param_names(cfg):
    torch.manual_seed(0)
    return {n for n, _ in build_model(cfg).named_parameters()}


BASE = _param_names(tiny_cfg())


@pytest.mark.parametrize("key, value, prefix", [
    ("rca.enabled", False, "rca."), ("model.det_seg_head", False, ("det_seg.", "perspective.")),
    ("planner.temporal_lstm", False, "planner."), ("planner.enabled", False, "planner."),
])
def test_switch_changes_only_its_own_parameters(key, value, prefix):
    names = _param_names(tiny_cfg(**{key: value}))
    assert {n for n in BASE ^ names if not n.startswith(prefix)} == set()   # prefix: str or tuple
    assert BASE != names


def test_rca_off_passes_the_bev_through():
    cfg = tiny_cfg(**{"rca.enabled": False})
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    with torch.no_grad():
        outs, state = run_frames(model, cfg, frames=2)
    out = outs[-1][1]
    assert torch.equal(out["bev"], out["bev_raw"])
    assert all(r["route"] == "off" and math.isnan(r["R"]) for r in out["reliability"])
    assert len(state.slots[0].rca.bank) == 0


def test_filo_tau_and_kr_switches_change_routing_only():
    torch.manual_seed(0)
    results = {}
    for name, sets in {"base": {}, "nofilo": {"rca.filo": False}, "tau0": {"rca.tau": 0.0},
                       "kr1": {"rca.max_iters": 1}}.items():
        cfg = tiny_cfg(**sets)
        torch.manual_seed(0)
        model = build_model(cfg).eval()
        with torch.no_grad():
            outs, state = run_frames(model, cfg, frames=3)
        results[name] = (outs, state)
    base_traces = [o["reliability"][0] for _, o in results["base"][0]]
    assert all(t["route"] in ("first", "fallback", "repaired") for t in base_traces)
    assert len(results["base"][1].slots[0].rca.buffer) > 0
    assert len(results["nofilo"][1].slots[0].rca.buffer) == 0
    assert [o["reliability"][0]["route"] for _, o in results["tau0"][0]][1:] == ["reliable", "reliable"]
    assert all(o["reliability"][0]["iters"] <= 1 for _, o in results["kr1"][0])
    # the first frame does not depend on any of these switches
    first = [r[0][0][1]["bev"] for r in results.values()]
    assert all(torch.allclose(first[0], f) for f in first[1:])


def test_det_seg_head_off_outputs_and_loss():
    cfg = tiny_cfg(**{"model.det_seg_head": False})
    torch.manual_seed(0)
    model = build_model(cfg).train()
    outs, _ = run_frames(model, cfg, frames=2)
    batch, out = outs[-1]
    for key in ("det_logits", "det_boxes", "seg_logits", "track_ids", "motion", "heatmap"):
        assert key not in out
    assert out["plan"].shape == (2, 3, cfg.data.plan_steps, 2) and "map_logits" in out
    losses = model.loss(out, batch)
    assert not {"det", "seg", "motion"} & set(losses) and {"plan", "map", "mem"} <= set(losses)
    losses["total"].backward()
    tr = out["reliability"][0]
    assert tr["conf"] is None and tr["entropy"] is None and 0.0 <= tr["R"] <= 1.0


def test_stage_one_is_perception_only():
    cfg = tiny_cfg()
    torch.manual_seed(0)
    model = build_model(cfg).train()
    model.set_stage(1)
    outs, _ = run_frames(model, cfg, frames=1)
    losses = model.loss(outs[0][1], outs[0][0], stage=1)
    assert "plan" not in losses and "motion" not in losses and "det" in losses


def test_split_cue_heads_commute_with_the_eq4_blend():
    cfg = tiny_cfg()
    torch.manual_seed(0)
    model = build_model(cfg).train()
    a, b = torch.randn(1, cfg.model.embed, *cfg.data.bev_hw), torch.randn(1, cfg.model.embed, *cfg.data.bev_hw)
    lam = 0.3
    direct = model.cue_heads(lam * a + (1 - lam) * b)
    pa, pb = model._cue_first(a), model._cue_first(b)
    split = model._cue_rest({k: lam * pa[k] + (1 - lam) * pb[k] for k in pa})
    for key in ("heatmap", "seg_logits"):
        assert torch.allclose(direct[key], split[key], atol=1e-5)
    assert model.det_seg.seg_head[1].training            # cue passes leave BatchNorm in training mode
