"""Bad input found by the issue-19 attack, each refused with one UserError that names the problem and
the fix (the CLI turns it into one line and exit 2), before any work; and the corner cases that used
to return garbage."""
import math

import numpy as np
import pytest
import torch

from rctad.config import ConfigError, build_config
from rctad.config import build_config as _build_config
from rctad.errors import UserError


class _Evil:
    """A pickle that would create a file when unpickled by a full (unsafe) torch.load."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_a_crafted_pickle_is_refused_and_never_runs(tmp_path):
    from rctad.runtime.checkpoint import load_checkpoint
    path, marker = tmp_path / "evil.pt", tmp_path / "pwned"
    torch.save({"model": {}, "config": {}, "x": _Evil(marker)}, path)
    with pytest.raises(UserError, match="refused unread and nothing in it ran") as err:
        load_checkpoint(path)
    assert "weights_only=False" not in str(err.value) and "\n" not in str(err.value)
    from rctad.model.backbone import ResNet, load_torchvision_weights as load_pretrained
    with pytest.raises(UserError, match="pretrained backbone file .* refused unread") as err:   # --pretrained too
        load_pretrained(ResNet(18), path)
    assert "weights_only=False" not in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(UserError, match="is a folder"):
        load_pretrained(ResNet(18), tmp_path)
    assert not marker.exists()


@pytest.mark.parametrize("make, message", [
    (lambda p: p.mkdir(), "is a folder; pass a file in it"),
    (lambda p: p.write_bytes(b"x" * 100), "truncated or not a torch file"),
    (lambda p: torch.save({"model": {}, "config": "tiny"}, p), "not an rctad checkpoint"),
])
def test_checkpoints_that_are_not_ours(tmp_path, make, message):
    from rctad.runtime.checkpoint import load_checkpoint
    path = tmp_path / "c.pt"
    make(path)
    with pytest.raises(UserError, match=message):
        load_checkpoint(path)


@pytest.mark.parametrize("key, value, message", [
    ("data.bev_hw", "50", r"data.bev_hw must be H,W: two positive integers"),
    ("data.image_hw", "0,352", r"data.image_hw must be H,W"),
    ("train.lr", "nan", "must be a finite number"),
    ("rca.tau", "inf", "must be a finite number"),
    ("train.backbone_lr_mult", "-1", "must be a finite number >= 0"),
])
def test_bad_settings_are_refused_at_the_config(key, value, message):
    with pytest.raises(ConfigError, match=message):
        build_config("tiny", overrides={key: value})


def test_config_files_that_are_not_toml_text(tmp_path):
    binary = tmp_path / "bad.toml"
    binary.write_bytes(b"\xff\xfe[train]\n")
    with pytest.raises(ConfigError, match="is not UTF-8 text"):
        build_config("tiny", toml_path=binary)
    with pytest.raises(ConfigError, match="is a folder"):
        build_config("tiny", toml_path=tmp_path)


def test_weights_of_other_sizes_name_the_tensor_not_a_dump(small_checkpoint):
    from rctad.runtime.model_io import load_model_for_eval
    with pytest.raises(UserError, match=r"trained with other model sizes .* drop the --set model"):
        load_model_for_eval(small_checkpoint, {"model.embed": 48, "model.heads": 4}, torch.device("cpu"))


def test_defocus_blur_on_a_tiny_image_is_not_black():
    from rctad.corruptions import corrupt
    img = np.full((8, 8, 3), 120, np.uint8)
    out = corrupt(img, "defocus_blur", 1, seed=0)
    assert out.shape == img.shape and out.mean() > 100


def test_show_refuses_a_negative_sample_index():
    from rctad.data.visualize import find_record
    with pytest.raises(UserError, match="sample index -1 is outside the split's 2 samples; pass 0..1"):
        find_record(["a", "b"], "-1")


def test_synth_refuses_a_negative_seed(tmp_path):
    from rctad.synth import write_dataset
    with pytest.raises(UserError, match="--seed must be a non-negative integer"):
        write_dataset(tmp_path / "s", seed=-1)
    assert not (tmp_path / "s").exists()


def test_finite_check_keeps_ordinary_values():
    cfg = build_config("tiny", overrides={"train.lr": "2e-4", "data.bev_hw": "100,100"})
    assert math.isclose(cfg.train.lr, 2e-4) and cfg.data.bev_hw == (100, 100)


def test_eval_refuses_a_file_as_out_and_bad_grids_before_any_work(small_checkpoint, tmp_path):
    from rctad.evaluation.grid import evaluate_grid
    from rctad.evaluation.grid_spec import GridSpec
    from rctad.evaluation.request import EvalRequest
    from rctad.evaluation.runner import evaluate
    target = tmp_path / "results.txt"
    target.write_text("mine")
    with pytest.raises(UserError, match="is a file; pass a folder path"):
        evaluate(EvalRequest(checkpoint=small_checkpoint, out=target, device="cpu"))
    assert target.read_text() == "mine"
    with pytest.raises(UserError, match="unknown planning protocol"):
        evaluate(EvalRequest(checkpoint=small_checkpoint, out=tmp_path / "e", planning_protocol="nope"))
    for spec, message in ((GridSpec(corrupt="motion_blur", severities=(3,), frames="bursts:x"), "frames"),
                          (GridSpec(corrupt="motion_blur", severities=(3,), baseline=str(tmp_path)), "no grid.json"),
                          (GridSpec(corrupt="motion_blur:9", severities=(3,)), "--severity")):
        with pytest.raises(UserError, match=message):
            evaluate_grid(EvalRequest(checkpoint=small_checkpoint, out=tmp_path / "g", device="cpu"), spec)
        assert not (tmp_path / "g").exists() and not (tmp_path / "e").exists()


def test_eval_into_an_existing_or_locked_run_is_refused_before_any_work(small_checkpoint, tmp_path):
    """An existing run is kept unless --overwrite; a live writer's lock refuses a second eval at once,
    naming the holder's pid; in both cases no file changes (issue 19)."""
    import os
    import subprocess
    import sys
    from rctad.ablation import no_filo
    from rctad.ablation.run import run_ablation
    from rctad.evaluation.grid import evaluate_grid
    from rctad.evaluation.grid_spec import GridSpec
    from rctad.evaluation.request import EvalRequest
    from rctad.evaluation.runner import evaluate
    old = tmp_path / "old"
    old.mkdir()
    (old / "metrics.json").write_text('{"detection": {}}')
    req = EvalRequest(checkpoint=small_checkpoint, out=old, device="cpu")
    for run in (lambda: evaluate(req), lambda: evaluate_grid(req, GridSpec(corrupt="motion_blur", severities=(3,))),
                lambda: run_ablation(req, [no_filo()])):
        with pytest.raises(UserError, match="already holds a run; pass --overwrite"):
            run()
    assert [p.name for p in old.iterdir()] == ["metrics.json"]
    (tmp_path / ".new.lock").write_text(str(os.getpid()))   # a live writer other than the CLI's process
    cli = subprocess.run([sys.executable, "-m", "rctad", "eval", "-c", str(small_checkpoint), "--out",
                          str(tmp_path / "new"), "--device", "cpu"], capture_output=True, text=True, timeout=300)
    assert cli.returncode == 2 and f"another rctad process (pid {os.getpid()})" in cli.stderr
    assert "Traceback" not in cli.stderr and not (tmp_path / "new").exists()


def test_a_rejected_train_changes_no_file(small_dataroot, tmp_path):
    """An old run is refused, kept by a rejected --overwrite, and a live writer's lock is honoured (on
    the small test set: the embedded default is never written by the suite)."""
    import os
    from conftest import small_overrides
    from rctad.config import parse_sets
    from rctad.train.loop import train
    small = parse_sets(small_overrides(small_dataroot))
    build_config = lambda preset: _build_config(preset, overrides=small)   # noqa: E731
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.toml").write_text("the earlier run's config")
    with pytest.raises(UserError, match="already holds a training run \\(config.toml\\); pass --resume"):
        train(build_config("tiny"), run, show_progress=False)
    with pytest.raises(UserError, match="pass one of them"):
        train(build_config("tiny"), run, resume=True, overwrite=True, show_progress=False)
    with pytest.raises(UserError, match="stage 1 has no steps"):   # --overwrite clears only after every check
        train(build_config("tiny"), run, overwrite=True, max_steps=0, show_progress=False)
    assert [p.name for p in run.iterdir()] == ["config.toml"] and (run / "config.toml").read_text() == "the earlier run's config"
    (tmp_path / ".run.lock").write_text(str(os.getppid()))   # a live writer
    with pytest.raises(UserError, match=f"another rctad process \\(pid {os.getppid()}\\)"):
        train(build_config("tiny"), run, overwrite=True, show_progress=False)
    (tmp_path / ".run.lock").unlink()
    with pytest.raises(UserError, match="has no steps"):
        train(build_config("tiny"), tmp_path / "new", max_steps=0, show_progress=False)
    assert not (tmp_path / "new").exists()


def test_bench_refuses_bad_iterations_before_writing_data(small_checkpoint, tmp_path, monkeypatch):
    from rctad.evaluation.bench import run_bench
    monkeypatch.chdir(tmp_path)
    with pytest.raises(UserError, match="--iters must be >= 1"):
        run_bench(small_checkpoint, tmp_path / "b", iters=0)
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "metrics.json").write_text("{}")
    with pytest.raises(UserError, match="already holds a run; pass --overwrite"):
        run_bench(small_checkpoint, tmp_path / "b", iters=1)
    assert [p.name for p in (tmp_path / "b").iterdir()] == ["metrics.json"]


def test_leftovers_of_a_killed_synth_are_removed_and_live_ones_kept(tmp_path):
    import os
    from rctad.synth.writer import remove_stale_partials
    dead = tmp_path / ".set.partial-999999999-1"
    live = tmp_path / f".set.partial-{os.getpid()}-2"
    other = tmp_path / ".other.partial-999999999-1"
    for d in (dead, live, other):
        (d / "samples").mkdir(parents=True)
    assert remove_stale_partials(tmp_path / "set") == [dead]
    assert not dead.exists() and live.exists() and other.exists()


# ---- rctad report: what is not a run is refused -------------------------------------------------
def test_report_refuses_what_is_not_a_run(tmp_path):
    """A missing path, a file, an empty folder, a corrupt or foreign metrics.json: one line each."""
    from rctad.reports.markdown import write_report

    out = tmp_path / "r.md"
    (tmp_path / "empty").mkdir()
    (tmp_path / "afile").write_text("x")
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "metrics.json").write_text("{not json")
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "metrics.json").write_text('{"accuracy": 0.9}')
    cases = {tmp_path / "nope": "does not exist", tmp_path / "afile": "is a file",
             tmp_path / "empty": "holds no run to report", corrupt: "not a readable metrics file",
             foreign: "none of the sections rctad writes"}
    for path, message in cases.items():
        with pytest.raises(UserError, match=message):
            write_report([path], out)
    assert not out.exists()


def test_a_full_disk_or_missing_folder_is_one_line_and_the_old_file_stays(tmp_path, monkeypatch):
    import errno
    import os
    from rctad.utils import io
    target = tmp_path / "metrics.json"
    target.write_text("old")

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(io.os, "fsync", full)
    with pytest.raises(UserError, match="cannot write .*metrics.json': No space left on device"):
        io.atomic_write_json(target, {"new": 1})
    monkeypatch.undo()
    assert target.read_text() == "old" and sorted(os.listdir(tmp_path)) == ["metrics.json"]
    (tmp_path / "afile").write_text("x")
    with pytest.raises(UserError, match="cannot write"):
        io.atomic_write_text(tmp_path / "afile" / "m.json", "x")   # its folder is a file
    with pytest.raises(KeyError):   # the writer's own errors pass through unchanged
        with io.atomic_path(tmp_path / "p.png"):
            raise KeyError("writer bug")
    assert not list(tmp_path.glob(".p.png.*"))


def test_eval_refuses_a_disk_too_small_for_the_predictions_before_inference(small_checkpoint, tmp_path, monkeypatch):
    import shutil
    from collections import namedtuple
    from rctad.evaluation import runner
    from rctad.evaluation.request import EvalRequest
    from rctad.evaluation.runner import evaluate
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(10**9, 10**9 - 4096, 4096))
    monkeypatch.setattr(runner, "_run_model", lambda *a: pytest.fail("inference ran"))
    with pytest.raises(UserError, match=r"has 0 MiB free, and this run needs about \d+ MiB; free space"):
        evaluate(EvalRequest(checkpoint=small_checkpoint, out=tmp_path / "e", device="cpu"))
    assert not (tmp_path / "e").exists()
