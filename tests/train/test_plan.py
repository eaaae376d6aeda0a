"""The training plan (rctad/train/plan.py): the paper's recipe in epochs over the run's split at a
global batch, and the memory check that refuses a run before its first step (rctad/train/memory.py)."""
from __future__ import annotations

from types import SimpleNamespace

import pytest

from rctad.config import build_config
from rctad.errors import UserError
from rctad.train.memory import GIB, estimate, stream_parts
from rctad.train.plan import plan_training, resolve_plan


def split(lengths):
    """Scene-ordered stand-in records: one scene per entry of `lengths` frames."""
    return [SimpleNamespace(scene_token=f"s{i}") for i, n in enumerate(lengths) for _ in range(n)]


def cfg_with(**train):
    return build_config("tiny", overrides={f"train.{k}": v for k, v in train.items()})


def test_paper_presets_plan_50_epochs_at_global_batch_8_without_any_set():
    for preset in ("t", "l"):
        t = build_config(preset).train
        assert (t.global_batch, t.stage1_epochs + t.stage2_epochs) == (8, 50)
        assert (t.lr, t.weight_decay) == (1e-4, 1e-3)


def test_one_stream_plays_every_frame_once_per_epoch():
    records = split([7, 12, 5])                                   # 24 frames, uneven scenes
    plan = plan_training(cfg_with(global_batch=1, stage1_epochs=3, stage2_epochs=2), records, world=1)
    assert plan.streams_per_rank == 1 and plan.steps == {1: 3 * 24, 2: 2 * 24} and plan.frames == 24


def test_global_batch_is_spread_over_the_ranks():
    records = split([10] * 4)
    one = plan_training(cfg_with(global_batch=8, stage1_epochs=3, stage2_epochs=2), records, world=1)
    assert one.streams_per_rank == 8 and one.steps == {1: 30, 2: 20}      # a scene per slot: 10 steps an epoch
    two = plan_training(cfg_with(global_batch=8, stage1_epochs=3, stage2_epochs=2), records, world=2)
    assert two.streams_per_rank == 4 and two.global_batch == 8 and two.steps == {1: 30, 2: 20}
    few = plan_training(cfg_with(global_batch=2, stage1_epochs=1, stage2_epochs=1), records, world=1)
    assert few.steps == {1: 20, 2: 20}                                      # two scenes per slot
    acc = plan_training(cfg_with(global_batch=2, accumulate=2, stage1_epochs=1, stage2_epochs=0,
                                 stage2_steps=7), split([5, 4]), world=1)
    assert acc.streams_per_rank == 1 and acc.steps == {1: 5, 2: 7}         # ceil(9 frames / 2), steps as given
    with pytest.raises(UserError, match="does not split over 3 rank"):
        plan_training(cfg_with(global_batch=8), records, world=3)


def test_plan_without_epochs_keeps_the_steps_and_batch_of_the_config():
    cfg = cfg_with(batch_size=3, stage1_steps=11, stage2_steps=4)
    run_cfg, plan = resolve_plan(cfg, split([6, 6]), world=2)
    assert plan.steps == {1: 11, 2: 4} and plan.streams_per_rank == 3 and plan.global_batch == 6
    assert run_cfg.to_dict() == cfg.to_dict()


def test_resolved_config_records_the_derived_steps_and_streams():
    run_cfg, plan = resolve_plan(cfg_with(global_batch=4, stage1_epochs=2, stage2_epochs=1), split([3, 3]), world=2)
    assert (run_cfg.train.batch_size, run_cfg.train.stage1_steps, run_cfg.train.stage2_steps) == (2, 6, 3)
    text = "\n".join(plan.lines())
    assert "stage 1: 6 steps (2 epochs)" in text and "global batch 4 = 2 stream(s) per rank x 2 rank(s)" in text


def test_memory_estimate_grows_with_streams_and_checkpointing_lowers_it():
    cfg = build_config("t")
    one, eight = estimate(cfg, 1, 10**8), estimate(cfg, 8, 10**8)
    assert eight.per_rank - one.per_rank == pytest.approx(7 * one.per_stream)
    ckpt = estimate(cfg.with_overrides({"model.activation_checkpointing": True}), 1, 10**8)
    assert ckpt.per_stream < one.per_stream
    parts = stream_parts(build_config("l"))
    assert parts["image"] == pytest.approx(stream_parts(cfg)["image"] * 4 * 2566.7 / 1741.4)


def test_a_run_that_cannot_fit_is_refused_before_anything_is_written(small_dataroot, monkeypatch, tmp_path):
    import rctad.train.memory as memory
    from conftest import small_overrides
    from rctad.config import parse_sets
    from rctad.train.loop import train
    monkeypatch.setattr(memory, "free_bytes", lambda device: (4 * GIB, "available RAM"))
    where = ("data.dataroot", "data.train_split", "data.val_split")      # where only: the t preset's sizes stay
    data = {k: v for k, v in parse_sets(small_overrides(small_dataroot)).items() if k in where}
    data["data.version"] = "v1.0-mini"
    with pytest.raises(UserError) as err:          # the t preset's sizes on the small set's tables
        train(build_config("t", overrides=data), tmp_path / "run", show_progress=False, device="cpu")
    line = str(err.value)
    assert "\n" not in line and "needs about" in line and "8 stream(s)" in line and "4.0 GiB is free" in line
    assert "train.global_batch" in line and "model.activation_checkpointing" in line
    assert not (tmp_path / "run").exists()


def test_recipe_settings_not_in_the_paper_are_switches():
    import torch
    from rctad.train.optim import build_scheduler, param_groups
    net = torch.nn.Sequential(torch.nn.Linear(3, 3), torch.nn.LayerNorm(3))
    default = param_groups(net, cfg_with().train)
    assert sorted(g["weight_decay"] for g in default) == [0.0, 1e-3]          # none on norms and biases
    assert {g["weight_decay"] for g in param_groups(net, cfg_with(decay_norms_biases=True).train)} == {1e-3}
    for floor in (0.01, 0.0):
        opt = torch.optim.AdamW(net.parameters(), lr=1.0)
        sched = build_scheduler(opt, 10, 0, cfg_with(lr_floor=floor).train.lr_floor)
        for _ in range(10):
            opt.step()
            sched.step()
        assert sched.get_last_lr()[0] == pytest.approx(floor)


def test_one_cosine_continues_stage_one_decay_in_stage_two():
    """train.one_cosine: stage 2 (60 steps) starts where stage 1 (40 steps) left the cosine, with no
    second warm-up, and ends at the floor; off, stage 2 warms up again and decays on its own."""
    import math

    import torch
    from rctad.train.optim import build_scheduler

    def lrs(**kw):
        opt = torch.optim.AdamW(torch.nn.Linear(2, 2).parameters(), lr=1.0)
        sched, out = build_scheduler(opt, 60, 10, 0.0, **kw), []
        for _ in range(60):
            out.append(sched.get_last_lr()[0])
            opt.step()
            sched.step()
        return out
    whole = lrs(offset=40, span=100)
    assert whole[0] == pytest.approx(0.5 * (1 + math.cos(math.pi * 30 / 90)))     # step 40 of 100, warm-up 10
    assert whole == sorted(whole, reverse=True) and whole[-1] == pytest.approx(0.5 * (1 + math.cos(math.pi * 89 / 90)))
    fresh = lrs()
    assert fresh[0] == pytest.approx(1 / 10) and max(fresh) == pytest.approx(1.0)   # its own warm-up (10 <= 60 // 5)
    assert cfg_with().train.one_cosine is False


def test_config_toml_of_a_run_records_its_plan(small_dataroot, tmp_path, capsys):
    from conftest import small_overrides
    from rctad.config import load_toml, parse_sets
    from rctad.train.loop import train
    sets = parse_sets(small_overrides(small_dataroot, ["train.global_batch=2", "train.stage1_epochs=1",
                                                       "train.stage2_epochs=1"]))
    train(build_config("tiny", overrides=sets), tmp_path / "run", max_steps=1, show_progress=True)
    text = (tmp_path / "run" / "config.toml").read_text()
    assert text.startswith("# plan: stage 1: 8 steps (1 epochs), stage 2: 8 steps (1 epochs) over 16 training frames")
    assert "# plan: memory estimated at" in text and "plan: global batch 2 = 2 stream(s)" in capsys.readouterr().out
    stored = load_toml(tmp_path / "run" / "config.toml")["train"]
    assert (stored["batch_size"], stored["stage1_steps"], stored["global_batch"]) == (2, 8, 2)
