"""Each switch of a departure from the paper (docs/paper-to-code.md) changes what its name says and
nothing else; the defaults keep what the shipped model computes (tests/test_zoo.py)."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from test_rca import HW, C, clean_bev, make_rca, pose, run  # noqa: E402

from rctad.config import ConfigError, build_config
from rctad.model.params import rca_params
from rctad.model.rca import RcaSlot
from rctad.model.rca.cues import conf_cue


def test_conf_cue_mean_is_the_papers_mean_confidence_and_decisive_is_2p_minus_1():
    logits = torch.full((2, 8, 8), -10.0)
    for i in range(4):                                         # four isolated peaks at p = 0.1
        logits[0, 2 * i, 2 * i] = torch.logit(torch.tensor(0.1))
    assert conf_cue(logits, k=4, rule="mean") == pytest.approx(0.1, abs=1e-5)
    assert conf_cue(logits, k=4, rule="decisive") == pytest.approx(0.8, abs=1e-5)
    assert conf_cue(logits, k=4) == conf_cue(logits, k=4, rule="decisive")      # the default
    with pytest.raises(ValueError):
        conf_cue(logits, k=4, rule="median")


def _with_reference(rca, value: float):
    rca.cue_reference.fill_(value)
    return rca


def test_calibrate_cues_off_leaves_the_cues_as_computed():
    traces = {}
    for on in (True, False):
        rca, cfg = make_rca(**{"rca.calibrate_cues": on})
        _with_reference(rca, 0.5)                              # goodness 0.5 counts as clean
        slot = RcaSlot.create(rca_params(cfg))
        traces[on] = run(rca, slot, clean_bev())[1]
    raw, calibrated = traces[False]["clarity"], traces[True]["clarity"]
    assert calibrated == pytest.approx(min(1.0, raw / 0.5)) and calibrated != pytest.approx(raw)


def _repaired_run(**switches):
    rca, cfg = make_rca(**{"rca.max_iters": 3, "rca.tau": 0.7, **switches})
    slot = RcaSlot.create(rca_params(cfg))
    run(rca, slot, clean_bev())
    run(rca, slot, clean_bev())
    bad = torch.zeros(C, *HW)
    final, tr = run(rca, slot, bad)
    return rca, slot, final, tr, bad


def test_attention_input_raw_feeds_the_encoders_f_t_to_eq8():
    _, slot_a, final_a, tr_a, _ = _repaired_run(**{"rca.attention_input": "accepted"})
    rca_r, slot_r, final_r, tr_r, bad = _repaired_run(**{"rca.attention_input": "raw"})
    assert tr_a["route"] == tr_r["route"] == "repaired"
    assert torch.equal(slot_a.bank.frames[-1].feature, slot_r.bank.frames[-1].feature)   # routing unchanged
    assert not torch.allclose(final_a, final_r)
    fused_ref = rca_r.aggregate(slot_r.bank.frames[-1].feature, tr_r["R_final"], slot_r,
                                _ctx_at(pose()), [slot_r.buffer.entries[-1], slot_r.bank.frames[-1]], bad)
    assert torch.allclose(final_r, fused_ref, atol=1e-6)


def _ctx_at(p):
    from test_rca import ctx
    return ctx(p)


@pytest.mark.parametrize("policy", ["source", "frame", "skip"])
def test_fallback_reliability_policy_sets_what_the_bank_stores(policy):
    rca, cfg = make_rca(**{"rca.max_iters": 2, "rca.tau": 0.999, "rca.fallback_reliability": policy})
    slot = RcaSlot.create(rca_params(cfg))
    run(rca, slot, clean_bev())
    source = slot.bank.best().reliability
    _, tr = run(rca, slot, torch.zeros(C, *HW), pose(x=2.0))
    assert tr["route"] == "fallback"
    if policy == "skip":
        assert len(slot.bank) == 1
    else:
        assert len(slot.bank) == 2
        assert slot.bank.frames[-1].reliability == pytest.approx(source if policy == "source" else tr["R"])
    assert slot.buffer.entries[-1].reliability == pytest.approx(source)   # the FILO entry is not the policy's


@pytest.mark.parametrize("maintain", [True, False])
def test_maintain_reliable_frames_off_skips_step_4_for_reliable_frames(maintain):
    rca, cfg = make_rca(**{"rca.maintain_reliable_frames": maintain})
    slot = RcaSlot.create(rca_params(cfg))
    run(rca, slot, clean_bev())
    slot.buffer.push(clean_bev(), 0.9, pose())
    slot.buffer.push(clean_bev(), 0.1, pose())
    _, tr = run(rca, slot, clean_bev() * 1.01)
    assert tr["route"] == "reliable"
    strong = slot.buffer.entries[0]
    assert strong.age == (0 if maintain else 1)               # promotion (step 4) refreshes it, or not


def test_precise_bn_switch_decides_whether_the_statistics_are_recomputed(monkeypatch):
    import rctad.train.settle as settle
    calls = []
    monkeypatch.setattr(settle, "recompute_batchnorm_stats", lambda *a, **k: calls.append("bn"))
    monkeypatch.setattr(settle, "calibrate_reliability", lambda *a, **k: calls.append("cues"))
    for on in (True, False):
        settle.settle_statistics(None, build_config("tiny", overrides={"train.precise_bn": on}), Path("."))
    assert calls == ["bn", "cues", "cues"]


def test_the_passes_after_a_stage_play_the_configured_frame_counts(monkeypatch):
    import rctad.train.settle as settle
    calls = []
    monkeypatch.setattr(settle, "recompute_batchnorm_stats", lambda *a, frames=None, **k: calls.append(("bn", frames)))
    monkeypatch.setattr(settle, "calibrate_reliability", lambda *a, frames=None, **k: calls.append(("cues", frames)))
    settle.settle_statistics(None, build_config("tiny"), Path("."))
    settle.settle_statistics(None, build_config("tiny", overrides={"train.bn_frames": 5, "train.calibration_frames": 3}),
                             Path("."))
    assert calls == [("bn", 64), ("cues", 48), ("bn", 5), ("cues", 3)]
    with pytest.raises(ConfigError, match=r"train\.calibration_frames must be >= 1"):
        build_config("tiny", overrides={"train.calibration_frames": 0})


@pytest.mark.parametrize("key,bad", [("rca.conf_cue", "median"), ("rca.attention_input", "fused"),
                                     ("rca.fallback_reliability", "drop")])
def test_switch_values_are_validated(key, bad):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        build_config("tiny", overrides={key: bad})


def test_defaults_are_todays_behaviour():
    r = build_config("tiny").rca
    assert (r.conf_cue, r.calibrate_cues, r.attention_input, r.fallback_reliability, r.maintain_reliable_frames) == \
        ("decisive", True, "accepted", "source", True)
    assert build_config("tiny").train.precise_bn is True
