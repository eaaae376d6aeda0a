"""RCA's calibration after a stage (rctad/train/calibrate.py, alpha_fit.py, settle.py): the cue reference
and floor come from clean training frames and the calibration faults (never the demo grid's), the Eq. 2
weights are fitted by the documented rules, and the end-of-stage passes scale with the run."""
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import small_overrides
from rctad.config import build_config, parse_sets
from rctad.train.alpha_fit import fit_alphas, reliability_all, goodness_matrix, simplex_grid

PAPER = (0.25, 0.30, 0.15, 0.20, 0.10)


def _row(iou=1.0, conf=1.0, entropy=0.0, stability=1.0, clarity=1.0):
    return {"iou": iou, "conf": conf, "entropy": entropy, "stability": stability, "clarity": clarity}


def test_the_simplex_grid_holds_every_weight_vector_of_the_step():
    grid = simplex_grid(0.05)
    assert grid.shape == (10626, 5)                            # C(24, 4)
    assert np.allclose(grid.sum(axis=1), 1.0) and (grid >= 0).all()


def test_missing_cues_are_renormalised_away_as_in_eq2():
    good, present = goodness_matrix([_row(iou=None, clarity=0.0)])
    r = reliability_all(good, present, np.array([[0.5, 0.0, 0.0, 0.0, 0.5], [1.0, 0.0, 0.0, 0.0, 0.0]]))
    assert r[0, 0] == pytest.approx(0.0) and r[0, 1] == pytest.approx(1.0)   # iou absent: clarity alone / none


def test_the_fit_weights_the_cue_that_separates_clean_from_corrupted():
    clean = [_row(clarity=1.0, iou=v) for v in np.linspace(0.6, 1.0, 40)]
    bad = [_row(clarity=0.1, iou=v) for v in np.linspace(0.6, 1.0, 40)]    # iou says nothing, clarity all
    fit = fit_alphas(clean, bad, tau=0.85, configured=PAPER)
    assert fit.fitted and fit.corrupted_routed == 1.0 and fit.clean_reliable >= 0.975
    assert fit.alphas[4] > 0.15 and sum(fit.alphas) == pytest.approx(1.0)
    assert fit.auroc == pytest.approx(1.0)


def test_the_configured_weights_stay_when_no_weights_keep_the_clean_frames_reliable():
    clean = [_row(iou=0.0, conf=0.0, entropy=1.0, stability=0.0, clarity=0.0)] * 10
    fit = fit_alphas(clean, [_row()] * 10, tau=0.85, configured=PAPER)
    assert not fit.fitted and fit.alphas == PAPER and fit.clean_reliable == 0.0


def test_ties_go_to_the_weights_nearest_the_configured_ones():
    rows = [_row()] * 10                                        # nothing separates: every weight routes none
    assert fit_alphas(rows, rows, tau=0.85, configured=PAPER).alphas == PAPER


def test_calibration_sets_buffers_and_weights_from_the_calibration_faults(small_dataroot):
    from rctad.model import build as build_model
    from rctad.pipeline import ensure_dataroot
    from rctad.train import calibrate
    from rctad.train.settle import with_fitted_alphas
    cfg, root = ensure_dataroot(build_config("tiny", overrides=parse_sets(small_overrides(small_dataroot))))
    model = build_model(cfg)
    out = calibrate.calibrate_reliability(model, cfg, root, frames=4)
    faults = ["gaussian_noise:1", "gaussian_noise:3", "patch:2", "patch:4"]
    assert out["faults"] == faults                                            # not the demo grid's faults
    assert out["frames"] == {"clean": 4, **{f: 4 for f in faults}}
    assert torch.isfinite(model.rca.cue_reference[4]) and torch.isfinite(model.rca.cue_floor[4])   # clarity
    fit = out["alphas"]
    assert model.rca.p.alphas == (tuple(fit["alphas"]) if fit["fitted"] else PAPER)
    assert with_fitted_alphas(cfg, out).rca.alphas == tuple(fit["alphas"])
    assert with_fitted_alphas(cfg, {"alphas": None}) is cfg


def test_end_of_stage_passes_scale_with_the_run(monkeypatch):
    from rctad.train import settle
    calls = []
    monkeypatch.setattr(settle, "recompute_batchnorm_stats", lambda *a, frames=None, **k: calls.append(("bn", frames)))
    monkeypatch.setattr(settle, "calibrate_reliability", lambda *a, frames=None, **k: calls.append(("cues", frames)))
    cfg = build_config("tiny")
    settle.settle_statistics(None, cfg, Path("."))
    settle.settle_statistics(None, cfg, Path("."), steps=3)
    settle.settle_statistics(None, cfg, Path("."), steps=5000)
    assert calls == [("bn", 64), ("cues", 48), ("bn", 16), ("cues", 16), ("bn", 64), ("cues", 48)]
    capped, line = settle.pass_lines(cfg, {1: 3, 2: 160})
    assert capped == "plan: --max-steps caps stage 1 at 3 of its 320 steps"
    assert "stage 1: 16 BatchNorm + 80 RCA calibration frames" in line and "stage 2: 64 BatchNorm + 240" in line
