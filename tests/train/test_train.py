"""Training: exact resume after a kill, DDP (gloo, 2 processes) against 1 process, the non-finite
guard, and clear errors for bad config."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from rctad.config import build_config, parse_sets
from rctad.runtime.checkpoint import load_checkpoint

from conftest import small_overrides
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONHASHSEED": "0"}


def _cli(args, **kw):
    return subprocess.run([sys.executable, "-m", "rctad", *args], env=ENV, capture_output=True, text=True, **kw)


def _sets(dataroot, extra=()):
    out = []
    for s in small_overrides(dataroot, extra):
        out += ["--set", s]
    return out


def _weights(path):
    return load_checkpoint(path)["model"]


def test_kill_and_resume_gives_the_uninterrupted_weights(small_dataroot, tmp_path):
    sets = _sets(small_dataroot, ["train.stage=1", "train.stage1_steps=6", "train.ckpt_every=1"])
    full = _cli(["train", *sets, "--out", str(tmp_path / "full")], timeout=600)
    assert full.returncode == 0, full.stderr[-2000:]

    run = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "rctad", "train", *sets, "--out", str(run)], env=ENV,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while time.time() < deadline:
        if (run / "last.pt").exists() and load_checkpoint(run / "last.pt")["step"] >= 3:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    killed_at = load_checkpoint(run / "last.pt")["step"]
    assert 3 <= killed_at < 6 and not (run / "final.pt").exists(), "the kill must land mid-run"

    resumed = _cli(["train", *sets, "--out", str(run), "--resume"], timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    a, b = _weights(tmp_path / "full" / "final.pt"), _weights(run / "final.pt")
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), f"{k} differs after resume (killed at step {killed_at})"


def test_two_process_gloo_matches_one_process(small_dataroot, tmp_path):
    """Same global batch (2 streams): 1 process x 2 streams vs 2 processes x 1 stream, BatchNorm
    frozen (gloo on CPU cannot synchronise its batch statistics; on GPUs SyncBatchNorm does).
    Tolerance: 1e-4 relative on every logged loss term (float sums in another order)."""
    common = _sets(small_dataroot, ["train.stage=1", "train.stage1_steps=3", "train.ckpt_every=100", "model.norm_eval=true"])
    one = _cli(["train", *common, "--set", "train.batch_size=2", "--out", str(tmp_path / "one")], timeout=600)
    assert one.returncode == 0, one.stderr[-2000:]
    two = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
                          "-m", "rctad", "train", *common, "--set", "train.batch_size=1", "--out", str(tmp_path / "two")],
                         env=ENV, capture_output=True, text=True, timeout=600)
    assert two.returncode == 0, two.stderr[-3000:]
    log1 = [json.loads(x) for x in (tmp_path / "one" / "metrics.jsonl").read_text().splitlines()]
    log2 = [json.loads(x) for x in (tmp_path / "two" / "metrics.jsonl").read_text().splitlines()]
    assert len(log1) == len(log2) == 3, "rank 0 alone writes the log"
    for r1, r2 in zip(log1, log2):
        assert r1["total"] == pytest.approx(r2["total"], rel=1e-4)
    assert sorted(p.name for p in (tmp_path / "two").glob("*.pt")) == ["final.pt", "last.pt"]


def test_non_finite_loss_stops_with_the_step_named_and_keeps_the_checkpoint(small_dataroot, tmp_path):
    from rctad.train.loop import NonFiniteLoss, train

    cfg = build_config("tiny", overrides=parse_sets(small_overrides(small_dataroot, ["train.stage=1", "train.stage1_steps=5", "train.ckpt_every=1"])))
    with pytest.raises(NonFiniteLoss, match=r"stage 1 step 3 .*last good checkpoint kept"):
        train(cfg, tmp_path / "run", show_progress=False, fail_at_step=3)
    assert load_checkpoint(tmp_path / "run" / "last.pt")["step"] == 2


def test_snapshots_keep_the_weights_of_each_step(small_dataroot, tmp_path):
    """train.snapshot_every: weights-only snapshots (for benchmarks/learning_curve.py) of the live model."""
    from rctad.train.loop import snapshot_path, train

    cfg = build_config("tiny", overrides=parse_sets(small_overrides(small_dataroot, [
        "train.stage=1", "train.stage1_steps=4", "train.snapshot_every=2"])))
    train(cfg, tmp_path / "run", show_progress=False)
    two, four = (load_checkpoint(snapshot_path(tmp_path / "run", 1, k)) for k in (2, 4))
    assert (two["step"], four["step"]) == (2, 4) and "optimizer" not in two
    assert sorted(p.name for p in (tmp_path / "run" / "snapshots").iterdir()) == [
        "stage1_step000002.pt", "stage1_step000004.pt"]
    assert any(not torch.equal(two["model"][k], four["model"][k]) for k in two["model"])


@pytest.mark.parametrize("args, needle", [
    (["--set", "train.lrr=1"], "unknown config key 'train.lrr'"),
    (["--preset", "huge"], "unknown preset 'huge'"),
])
def test_bad_config_is_one_clear_line(args, needle, tmp_path):
    res = _cli(["train", *args, "--out", str(tmp_path / "x")])
    assert res.returncode == 2
    assert needle in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_resume_refuses_a_checkpoint_of_another_preset(small_checkpoint, tmp_path):
    """The shared session checkpoint (preset tiny) stands in for the run's last.pt: no training of its own."""
    run = tmp_path / "run"
    run.mkdir()
    shutil.copy2(small_checkpoint, run / "last.pt")
    again = _cli(["train", "--preset", "t", "--out", str(run), "--resume"])
    assert again.returncode == 2 and "of preset 'tiny'" in again.stderr


def test_init_from_loads_the_weights_and_refuses_another_model(small_dataroot, small_checkpoint):
    """train.init_from (`rctad train --stage 2 --init-from <run>/stage1.pt`): the weights, or one clear error."""
    from rctad.errors import UserError
    from rctad.model import build_model
    from rctad.train.loop import init_weights

    cfg = build_config("tiny", overrides=parse_sets(small_overrides(small_dataroot, [f"train.init_from={small_checkpoint}"])))
    model = build_model(cfg)
    init_weights(model, cfg)
    saved = load_checkpoint(small_checkpoint)["model"]
    assert all(torch.equal(v, saved[k]) for k, v in model.state_dict().items())
    other = build_config("tiny", overrides=parse_sets(small_overrides(small_dataroot, [
        f"train.init_from={small_checkpoint}", "model.embed=32", "model.heads=4"])))
    with pytest.raises(UserError, match="does not fit this model"):
        init_weights(build_model(other), other)


def test_stage2_perception_lr_mult_scales_perception_only_in_stage_2():
    """train.stage2_perception_lr_mult: the encoder (backbone too) and perception heads at lr * mult in
    stage 2; the planner and RCA keep the base lr; stage 1 is untouched."""
    from rctad.model import build_model
    from rctad.train.optim import build_optimizer

    cfg = build_config("tiny", overrides={"train.stage2_perception_lr_mult": 0.1, "train.lr": 1e-3,
                                          "train.backbone_lr_mult": 0.5})
    model = build_model(cfg)
    lr_of = {}
    for stage in (1, 2):
        groups = build_optimizer(model, cfg.train, stage).param_groups
        lr_of[stage] = {id(p): g["lr"] for g in groups for p in g["params"]}
    named = dict(model.named_parameters())
    backbone = next(p for n, p in named.items() if ".backbone." in f".{n}")
    head = next(p for n, p in named.items() if n.startswith("det_seg."))
    planner = next(p for n, p in named.items() if n.startswith("planner."))
    rca = next(p for n, p in named.items() if n.startswith("rca."))
    assert lr_of[1][id(backbone)] == pytest.approx(5e-4) and lr_of[1][id(head)] == pytest.approx(1e-3)
    assert lr_of[2][id(backbone)] == pytest.approx(5e-5) and lr_of[2][id(head)] == pytest.approx(1e-4)
    assert lr_of[2][id(planner)] == pytest.approx(1e-3) and lr_of[2][id(rca)] == pytest.approx(1e-3)


def test_stage2_perception_lr_mult_zero_freezes_perception(small_dataroot, small_checkpoint, tmp_path):
    """train.stage2_perception_lr_mult=0: stage 2 leaves the encoder and perception heads exactly as they
    were (weights and BatchNorm statistics before the end-of-stage settling) and trains the planner."""
    from rctad.model import build_model
    from rctad.train.loop import train
    from rctad.train.optim import build_optimizer, freeze_for_stage

    cfg = build_config("tiny", overrides=parse_sets(small_overrides(small_dataroot, [
        "train.stage=2", "train.stage2_steps=3", "train.stage2_perception_lr_mult=0", "train.warmup_steps=0",
        f"train.init_from={small_checkpoint}"])))
    model = build_model(cfg)
    freeze_for_stage(model, cfg.train, 2)
    trained = {id(p) for g in build_optimizer(model, cfg.train, 2).param_groups for p in g["params"]}
    names = {n for n, p in model.named_parameters() if id(p) in trained}
    assert names and all(n.split(".", 1)[0] in ("planner", "rca") for n in names), sorted(names)[:5]
    freeze_for_stage(model, cfg.train, 1)
    assert all(p.requires_grad for p in model.parameters())

    before = _weights(small_checkpoint)
    result = train(cfg, tmp_path / "run", show_progress=False)
    after = _weights(result.final_checkpoint)
    perception = [k for k in before if k.split(".", 1)[0] in ("encoder", "det_seg", "map_head")
                  and not k.endswith(("running_mean", "running_var", "num_batches_tracked"))]
    assert perception and all(torch.equal(before[k], after[k]) for k in perception)
    planner = [k for k in before if k.startswith("planner.")]
    assert any(not torch.equal(before[k], after[k]) for k in planner)
