"""Precise BatchNorm statistics at the end of a stage (rctad/train/precise_bn.py) and the spread
subset of training frames it and the cue calibration play (rctad/data/streams.py)."""
from types import SimpleNamespace

import torch

from rctad.config import build_config, parse_sets
from rctad.data.streams import spread_subset

from conftest import small_overrides


def _records(scenes: int, per_scene: int):
    return [SimpleNamespace(scene_token=f"s{s}", index_in_scene=i) for s in range(scenes) for i in range(per_scene)]


def test_spread_subset_takes_runs_from_the_start_of_evenly_spaced_scenes():
    records = _records(10, 40)
    subset = spread_subset(records, 48, min_run=8)
    scenes = sorted({r.scene_token for r in subset}, key=lambda t: int(t[1:]))
    assert len(subset) == 48 and len(scenes) == 6
    assert scenes[0] == "s0" and scenes[-1] == "s9", "the subset spans the split, not its first scenes"
    for token in scenes:
        run = [r.index_in_scene for r in subset if r.scene_token == token]
        assert run == list(range(8)), "each scene contributes consecutive frames from its start"


def test_spread_subset_keeps_every_record_when_the_split_is_small():
    records = _records(2, 5)
    assert spread_subset(records, 48) == records
    assert spread_subset(records, 0) == records


def _setup(dataroot, extra=()):
    from rctad.model import build_model
    from rctad.pipeline import ensure_dataroot

    cfg = build_config("tiny", overrides=parse_sets(small_overrides(dataroot, extra)))
    torch.manual_seed(0)
    cfg, root = ensure_dataroot(cfg)
    return cfg, build_model(cfg), root


def _first_frames(cfg, dataroot, n):
    from rctad.pipeline import build_eval_stream, split_records
    records = spread_subset(split_records(cfg, dataroot, cfg.data.train_split), n)
    return list(iter(build_eval_stream(cfg, dataroot, records, batch_size=1)))[:n]


def test_recomputed_statistics_are_the_average_over_the_played_frames(small_dataroot):
    from rctad.train.precise_bn import recompute_batchnorm_stats

    cfg, model, root = _setup(small_dataroot)
    bn = model.encoder.backbone.bn1
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.fill_(5.0)               # moving averages of some other scene
            m.running_var.fill_(9.0)
    model.train()
    assert recompute_batchnorm_stats(model, cfg, root, frames=3) == 3
    assert model.training and bn.training and bn.momentum == 0.1, "modes and momentum are restored"

    seen = []                                       # what bn1 normalises, frame by frame
    hook = bn.register_forward_hook(lambda mod, inp, out: seen.append(inp[0].detach()))
    model.eval()
    state = model.init_state(1)
    with torch.no_grad():
        for batch in _first_frames(cfg, root, 3):
            _, state = model(batch, state)
    hook.remove()
    assert len(seen) == 3
    means = torch.stack([x.mean(dim=(0, 2, 3)) for x in seen])          # (frames, C)
    variances = torch.stack([x.transpose(0, 1).flatten(1).var(dim=1) for x in seen])
    assert torch.allclose(bn.running_mean, means.mean(0), atol=1e-5)
    assert torch.allclose(bn.running_var, variances.mean(0), rtol=1e-4, atol=1e-6)


def test_frozen_batchnorm_keeps_its_statistics(small_dataroot):
    from rctad.train.precise_bn import recompute_batchnorm_stats

    cfg, model, root = _setup(small_dataroot, ["model.norm_eval=true"])
    before = {k: v.clone() for k, v in model.state_dict().items() if "running" in k}
    assert recompute_batchnorm_stats(model, cfg, root, frames=3) == 0
    after = model.state_dict()
    assert all(torch.equal(v, after[k]) for k, v in before.items())
