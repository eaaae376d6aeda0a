"""The README's four-command workflow, typed as a user types it, in an empty folder: `rctad train`
(capped at 2 steps per stage, and at 2 frames in the statistics passes after each stage, as `rctad demo
--quick` caps them), `rctad eval --corrupt blur`, `rctad ablate --no-filo`, `rctad report`.
The embedded default there is a small 10-scene mini-format set written first (so the mini splits
apply), 2 samples per scene at a small image size; the commands do not know it is small."""
import os
import subprocess
import sys

import pytest

ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


def _rctad(args, cwd, timeout=900):
    return subprocess.run([sys.executable, "-m", "rctad", *args], cwd=cwd, env=ENV, capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    from rctad.synth import write_dataset
    root = tmp_path_factory.mktemp("empty")
    write_dataset(root / "data" / "nuscenes-synth", scenes=10, samples_per_scene=2, image_hw=(90, 160), seed=0,
                  version="v1.0-mini", workers=1)
    return root


def test_four_commands_exactly_as_typed(workdir):
    # the passes after a stage (precise BatchNorm, RCA's cue calibration: 16 frames each at the tiny preset's
    # 128x352, about 60 s here) are tested elsewhere; 2 frames each keep this test about what is typed
    train = _rctad(["train", "--max-steps", "2", "--set", "train.bn_frames=2", "--set", "train.calibration_frames=2"], workdir)
    assert train.returncode == 0, train.stderr[-2000:]
    assert (workdir / "runs" / "train" / "final.pt").is_file()

    blur = _rctad(["eval", "--corrupt", "blur"], workdir)
    assert blur.returncode == 0, blur.stderr[-2000:]
    assert "checkpoint: runs/train/final.pt (no --checkpoint given; written by `rctad train`)" in blur.stdout
    assert (workdir / "runs" / "eval-blur" / "grid.json").is_file()

    ablate = _rctad(["ablate", "--no-filo"], workdir)
    assert ablate.returncode == 0, ablate.stderr[-2000:]
    assert "checkpoint: runs/train/final.pt" in ablate.stdout
    assert (workdir / "runs" / "ablate" / "ablation.json").is_file()

    report = _rctad(["report"], workdir)
    assert report.returncode == 0, report.stderr[-2000:]
    assert report.stdout.strip() == "report.md"
    text = (workdir / "report.md").read_text()
    for row in ("motion_blur", "gaussian_blur", "defocus_blur", "no_filo"):
        assert row in text, row


def test_a_second_eval_does_not_overwrite_the_first(workdir):
    """The run folder a user already has (here one left by an earlier `rctad eval --corrupt motion_blur`)
    stays as it is; the new grid takes the next free name and says so."""
    if not (workdir / "runs" / "train" / "final.pt").is_file():
        pytest.skip("needs the workflow test's checkpoint")
    first = workdir / "runs" / "eval-motion_blur"
    first.mkdir(parents=True)
    (first / "grid.json").write_text("{}")
    again = _rctad(["eval", "--corrupt", "motion_blur", "--severity", "1", "--frames", "0.5"], workdir)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "grid directory: runs/eval-motion_blur-2" in again.stdout
    assert (workdir / "runs" / "eval-motion_blur-2" / "grid.json").is_file()
    assert (first / "grid.json").read_text() == "{}" and sorted(p.name for p in first.iterdir()) == ["grid.json"]


def test_report_with_nothing_under_runs_says_so(tmp_path):
    res = _rctad(["report"], tmp_path, timeout=120)
    assert res.returncode == 2 and "nothing to report: no run, grid, ablation or training directory under 'runs/'" in res.stderr
    assert res.stderr.count("\n") == 1 and not (tmp_path / "report.md").exists()
