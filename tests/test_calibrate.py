"""RCA's cue calibration after a stage (rctad/train/calibrate.py): the floor pass over black frames
runs the encoder once per distinct input, and the buffers it sets equal those of a pass without that
cache, bit for bit."""
import contextlib

import torch

from conftest import small_overrides
from rctad.config import build_config, parse_sets


def _model(small_dataroot):
    from rctad.model import build as build_model
    from rctad.pipeline import ensure_dataroot
    cfg, root = ensure_dataroot(build_config("tiny", overrides=parse_sets(small_overrides(small_dataroot))))
    return cfg, build_model(cfg), root


def test_floor_pass_through_the_cache_sets_the_same_buffers(small_dataroot, monkeypatch):
    import rctad.train.calibrate as calibrate
    cfg, model, root = _model(small_dataroot)
    cached = calibrate.calibrate_reliability(model, cfg, root, frames=6)
    buffers = (model.rca.cue_reference.clone(), model.rca.cue_floor.clone())
    assert model.encoder_cache is None, "the cache set before (none) is put back"

    monkeypatch.setattr(calibrate, "encoder_runs_once_per_input", lambda m: contextlib.nullcontext())
    plain = calibrate.calibrate_reliability(model, cfg, root, frames=6)
    assert cached == plain
    assert torch.equal(buffers[0], model.rca.cue_reference) and torch.equal(buffers[1], model.rca.cue_floor)


def test_six_black_frames_of_one_rig_are_encoded_once(small_dataroot):
    import rctad.train.calibrate as calibrate
    from rctad.corruptions.schedule import Schedule
    cfg, model, root = _model(small_dataroot)
    model.eval()
    with torch.no_grad(), calibrate.encoder_runs_once_per_input(model) as cache:
        calibrate._cue_quantiles(model, cfg, root, Schedule.parse(type="camera_crash", severity="5"), 0, 1, 6, 0.5)
    assert (cache.misses, cache.hits) == (1, 5)
