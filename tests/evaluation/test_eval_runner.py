"""`rctad eval` end to end on a trained (small) checkpoint: the run directory, `rctad score` giving
the same numbers from the saved predictions, a corruption grid, gloo 2-process = 1 process, errors."""
import json
import os
import subprocess
import sys

import pytest

from conftest import small_overrides

ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


def _cli(args, timeout=600):
    return subprocess.run([sys.executable, "-m", "rctad", *args], env=ENV, capture_output=True, text=True, timeout=timeout)


def _sets(dataroot):
    out = []
    for s in small_overrides(dataroot):
        if s.startswith("data."):
            out += ["--set", s]
    return out


@pytest.fixture(scope="module")
def eval_run(small_checkpoint, small_dataroot, tmp_path_factory):
    out = tmp_path_factory.mktemp("eval") / "run"
    res = _cli(["eval", "-c", str(small_checkpoint), *_sets(small_dataroot), "--out", str(out)])
    assert res.returncode == 0, res.stderr[-3000:]
    return out


def test_run_directory_has_every_file_and_protocol(eval_run):
    for name in ("config.toml", "metrics.json", "reliability.csv", "predictions/detection.json",
                 "predictions/tracking.json", "predictions/planning.jsonl", "predictions/motion.jsonl",
                 "predictions/segmentation.npz", "predictions/mapping.jsonl"):
        assert (eval_run / name).is_file(), name
    m = json.loads((eval_run / "metrics.json").read_text())
    assert m["run"]["split"] == "synth_val" and m["run"]["preset"] == "tiny"
    for task in ("detection", "tracking", "planning", "motion", "segmentation", "mapping"):
        assert m[task] is not None and m[task]["protocol"], task
    assert m["planning"]["protocol"].startswith("rctad") and "uniad" in m["planning"]
    assert m["protocols"]["planning"]["vad"]["protocol"].startswith("VAD")
    assert m["planning"]["planner_inputs"]
    bands = m["segmentation"]["by_range"]["bands"]
    assert list(bands)[0].startswith("0-") and all(set(b) == {"IoU", "mIoU"} for b in bands.values())
    rows = (eval_run / "reliability.csv").read_text().splitlines()
    assert rows[0].startswith("scene,frame,timestamp,sample_token") and len(rows) == 1 + 8  # 8 val samples


def test_score_recomputes_the_same_metrics(eval_run, small_dataroot, tmp_path):
    res = _cli(["score", str(eval_run / "predictions"), "--dataroot", str(small_dataroot), "--split", "synth_val",
                "--out", str(tmp_path / "m.json")])
    assert res.returncode == 0, res.stderr[-3000:]
    a = json.loads((eval_run / "metrics.json").read_text())
    b = json.loads((tmp_path / "m.json").read_text())
    for task in ("detection", "tracking", "segmentation", "mapping", "motion"):
        assert a[task] == b[task], task
    assert a["planning"]["L2"] == b["planning"]["L2"]


def test_corruption_grid_writes_conditions_and_robustness(small_checkpoint, small_dataroot, tmp_path):
    out = tmp_path / "grid"
    res = _cli(["eval", "-c", str(small_checkpoint), *_sets(small_dataroot), "--corrupt", "camera_crash",
                "--severity", "3", "--frames", "bursts:2:4", "--out", str(out)])
    assert res.returncode == 0, res.stderr[-3000:]
    grid = json.loads((out / "grid.json").read_text())
    assert set(grid["conditions"]) == {"clean", "camera_crash-s3"}
    rob = json.loads((out / "robustness.json").read_text())
    assert set(rob["metrics"]) >= {"NDS", "L2", "collision"} and "camera_crash" in rob["auroc"]
    csv = (out / "camera_crash-s3" / "reliability.csv").read_text().splitlines()[1:]
    flags = [int(r.split(",")[-1]) for r in csv]
    # bursts of 2 frames every 4 (phase drawn from the seed): half the frames, period 4
    assert sum(flags) == 4 and all(flags[i] == flags[i + 4] for i in range(4)), flags


def test_two_process_evaluation_equals_one_process(small_checkpoint, small_dataroot, tmp_path):
    args = ["eval", "-c", str(small_checkpoint), *_sets(small_dataroot), "--split", "synth_train"]
    one = _cli([*args, "--out", str(tmp_path / "one")])
    assert one.returncode == 0, one.stderr[-3000:]
    two = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
                          "-m", "rctad", *args, "--out", str(tmp_path / "two")], env=ENV, capture_output=True, text=True, timeout=600)
    assert two.returncode == 0, two.stderr[-3000:]
    a = json.loads((tmp_path / "one" / "metrics.json").read_text())
    b = json.loads((tmp_path / "two" / "metrics.json").read_text())
    for task in ("detection", "tracking", "segmentation", "mapping", "motion", "planning"):
        assert a[task] == b[task], task


@pytest.mark.parametrize("args, needle", [
    (["eval", "-c", "/nonexistent/final.pt"], "does not exist"),
    (["eval"], "--checkpoint is required"),
    (["eval", "-c", "x.pt", "--corrupt", "blurr"], "blurr"),
    (["eval", "-c", "x.pt", "--corrupt", "blur", "--severity", "7"], "--severity must be 1..5"),
])
def test_bad_eval_input_is_one_line(args, needle, tmp_path):
    """Run where no runs/train/final.pt and no shipped model exist (else `rctad eval` alone evaluates the
    shipped model, rctad/zoo.py)."""
    (tmp_path / "no_weights").mkdir()
    env = {**ENV, "RCTAD_WEIGHTS_DIR": str(tmp_path / "no_weights")}
    res = subprocess.run([sys.executable, "-m", "rctad", *args], env=env, cwd=tmp_path, capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 2 and needle in res.stderr and "Traceback" not in res.stderr, res.stderr


@pytest.mark.parametrize("args", [["eval", "-c", "/nonexistent/final.pt"], ["eval", "-c", "x.pt", "--corrupt", "blurr"],
                                  ["eval", "-c", "x.pt", "--corrupt", "blur", "--severity", "7"]])
def test_bad_eval_arguments_are_refused_before_torch_loads(args, tmp_path):
    """A typo costs no model import: the request, the grid's conditions and the checkpoint's path are
    checked by torch-free modules (rctad/evaluation/request.py, grid_spec.py) before anything loads."""
    code = ("import sys\nfrom rctad.cli.app import main\nsys.argv = ['rctad', *sys.argv[1:]]\ntry:\n    main()\n"
            "except SystemExit as e:\n    print('exit', e.code, 'torch' in sys.modules)")
    res = subprocess.run([sys.executable, "-c", code, *args], env=ENV, cwd=tmp_path, capture_output=True, text=True,
                         timeout=120)
    assert res.stdout.strip().splitlines()[-1] == "exit 2 False", (res.stdout, res.stderr)


def test_training_calibrates_rca_cues_on_clean_frames(small_checkpoint):
    import math
    from rctad.runtime.checkpoint import load_checkpoint
    weights = load_checkpoint(small_checkpoint)["model"]
    ref, floor = weights["rca.cue_reference"].tolist(), weights["rca.cue_floor"].tolist()
    assert len(ref) == 5 and all(math.isfinite(v) and 0 <= v <= 1 for v in ref), ref
    assert floor[4] < 0.5 * ref[4] and ref[4] > 0.5, "noisy cameras (the calibration faults) have little clarity, clean ones much"
    summary = json.loads((small_checkpoint.parent / "summary.json").read_text())
    assert summary["rca_cue_calibration"]["reference"]["clarity"] == pytest.approx(ref[4], rel=1e-6)
