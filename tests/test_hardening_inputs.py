"""Issue 37: the bad inputs and faults a new user met, each refused with one line and exit 2, no
traceback, nothing half-written; and the run lock taken before any work."""
import errno
import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import HANDMADE_VERSION as V
from rctad.data.build import load_records
from rctad.errors import UserError

SPLIT = "hand_all"


def run_cli(monkeypatch, capsys, *args) -> tuple[int, str]:
    """`rctad ARGS` in this process (main() as the console script runs it): (exit status, stderr)."""
    from rctad.cli import app as cli_app
    monkeypatch.setattr(sys, "argv", ["rctad", *map(str, args)])
    with pytest.raises(SystemExit) as stop:
        cli_app.main()
    return stop.value.code, capsys.readouterr().err


def one_line_exit_2(code: int, err: str, *words: str) -> None:
    assert code == 2, err
    assert err.strip().count("\n") == 0 and "Traceback" not in err, err
    for w in words:
        assert w in err, err


@pytest.fixture(scope="module")
def tokens(handmade_dataroot):
    return [r.token for r in load_records(handmade_dataroot, V, SPLIT, use_cache=False)]


def _box(token, **kw):
    box = {"sample_token": token, "translation": [1.0, 2.0, 0.5], "size": [1.9, 4.5, 1.6],
           "rotation": [1.0, 0.0, 0.0, 0.0], "velocity": [0.0, 0.0]}
    return {**box, **kw}


def _det(token, **kw):
    return _box(token, detection_name="car", detection_score=0.5, attribute_name="vehicle.parked", **kw)


def _trk(token, **kw):
    return _box(token, tracking_id="7", tracking_name="car", tracking_score=0.5, **kw)


META = {"use_camera": True, "use_lidar": False, "use_radar": False, "use_map": False, "use_external": False}


def _plans(tokens, first=None):
    rows = [{"sample_token": t, "command": 2, "plan": [[float(k), 0.0] for k in range(1, 7)]} for t in tokens]
    if first is not None:
        rows[0] = first(rows[0])
    return "".join((r if isinstance(r, str) else json.dumps(r)) + "\n" for r in rows)


def _submission(tokens, box, first):
    results = {t: [box(t)] for t in tokens}
    results[tokens[0]] = [first(box(tokens[0]))]
    return json.dumps({"meta": META, "results": results})


CASES = {
    "planning line is an array": ("planning.jsonl", lambda t: _plans(t, lambda r: json.dumps([1, 2])),
                                  ":1: field (the row): Input should be a valid dictionary"),
    "empty planning.jsonl": ("planning.jsonl", lambda t: "", "holds no rows"),
    "7 waypoints": ("planning.jsonl", lambda t: _plans(t, lambda r: {**r, "plan": r["plan"] + [[7.0, 0.0]]}),
                    "field plan: List should have at most 6 items, not 7"),
    "true as a coordinate": ("planning.jsonl", lambda t: _plans(t, lambda r: {**r, "plan": [[True, False]] * 6}),
                             "field plan[0][0]: Input should be a valid number (got true)"),
    "command 7": ("planning.jsonl", lambda t: _plans(t, lambda r: {**r, "command": 7}),
                  "field command: Input should be less than 3 (got 7)"),
    "not UTF-8": ("planning.jsonl", lambda t: b"\xff\xfe" + _plans(t).encode(), "is not UTF-8 text"),
    "detection_score a string": ("detection.json", lambda t: _submission(t, _det, lambda b: {**b, "detection_score": "0.5"}),
                                 "detection_score: Input should be a valid number"),
    "negative size": ("detection.json", lambda t: _submission(t, _det, lambda b: {**b, "size": [1.0, -4.5, 1.6]}),
                      "size[1]: Input should be greater than or equal to 0"),
    "token differs from key": ("detection.json",
                               lambda t: _submission(t, _det, lambda b: {**b, "sample_token": t[1]}),
                               f"has sample_token {{t1}}, filed under {{t0}}"),
    "tracking box without tracking_id": ("tracking.json",
                                         lambda t: _submission(t, _trk, lambda b: {k: v for k, v in b.items() if k != "tracking_id"}),
                                         "tracking_id: Field required"),
    "segmentation.npz not a zip": ("segmentation.npz", lambda t: b"this is not a zip archive", "is not a segmentation archive"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_prediction_files_are_one_line_exit_2(case, tokens, handmade_dataroot, tmp_path, monkeypatch, capsys):
    name, make, message = CASES[case]
    d = tmp_path / "pred"
    d.mkdir()
    data = make(tokens)
    (d / name).write_bytes(data if isinstance(data, bytes) else data.encode())
    out = tmp_path / "metrics.json"
    code, err = run_cli(monkeypatch, capsys, "score", d, "--dataroot", handmade_dataroot, "--version", V,
                        "--split", SPLIT, "--out", out)
    one_line_exit_2(code, err, message.format(t0=tokens[0], t1=tokens[1]), name)
    assert not out.exists()


def test_score_out_under_a_file_is_refused_before_scoring(tokens, handmade_dataroot, tmp_path, monkeypatch, capsys):
    from rctad.evaluation import scoring
    d = tmp_path / "pred"
    d.mkdir()
    (d / "planning.jsonl").write_text(_plans(tokens))
    (tmp_path / "afile").write_text("x")
    monkeypatch.setattr(scoring, "score_predictions", lambda *a, **k: pytest.fail("scoring ran"))
    code, err = run_cli(monkeypatch, capsys, "score", d, "--dataroot", handmade_dataroot, "--version", V,
                        "--split", SPLIT, "--out", tmp_path / "afile" / "m.json")
    one_line_exit_2(code, err, "afile' is a file")


@pytest.mark.parametrize("content, message", [
    (b"sample_token,camera,corrupted\n\xff\xfe,CAM_FRONT,1\n", "is not UTF-8 text"),
    (b"scene,frame,file\na,0,x.jpg\n", "lacks the column(s) sample_token, camera, corrupted"),
    (b"sample_token,camera,corrupted\nt1,CAM_FRONT,yes\n", ":2: field corrupted"),
    (b"sample_token,camera,corrupted\nt1,CAM_FRONT,1\nt1,CAM_FRONT,0\n", ":3: sample t1 camera CAM_FRONT appears twice"),
    (b"sample_token,camera,corrupted\nt1,CAM_FRONT\n", ":2: the row has 2 fields for 3 columns"),
])
def test_bad_manifests_are_one_line(tmp_path, content, message):
    from rctad.corruptions.export import read_manifest
    from rctad.data.images_from import ManifestFlags
    (tmp_path / "manifest.csv").write_bytes(content)
    for read in (read_manifest, ManifestFlags):
        with pytest.raises(UserError, match=None) as err:
            read(tmp_path)
        assert message in str(err.value) and "\n" not in str(err.value)


def test_empty_checkpoint_and_verify_are_refused(monkeypatch, capsys):
    from rctad.zoo import resolve_checkpoint
    with pytest.raises(UserError, match="--checkpoint is empty"):
        resolve_checkpoint("")
    one_line_exit_2(*run_cli(monkeypatch, capsys, "models", "--verify", ""), "--verify needs a shipped model's name")


def test_a_weights_dir_that_is_no_folder_is_refused(tmp_path, monkeypatch):
    from rctad.zoo import resolve_checkpoint, shipped_dir
    monkeypatch.setenv("RCTAD_WEIGHTS_DIR", str(tmp_path / "nope"))
    with pytest.raises(UserError, match="RCTAD_WEIGHTS_DIR is .*nope', which is not a folder"):
        resolve_checkpoint(None)
    monkeypatch.setenv("RCTAD_WEIGHTS_DIR", str(tmp_path))
    assert shipped_dir() == tmp_path


def test_export_refuses_a_version_the_embedded_set_lacks(tmp_path, monkeypatch):
    from rctad import pipeline
    from rctad.corrupt_export import ExportRequest, run_export
    monkeypatch.setattr(pipeline, "ensure_dataroot", lambda *a, **k: pytest.fail("the embedded set was touched"))
    with pytest.raises(UserError, match="--version v9.9: the embedded synthetic set is v1.0-mini; pass --dataroot"):
        run_export(ExportRequest(dataroot=None, version="v9.9", split=None, out=str(tmp_path / "x"), type="Fog"))
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("fault, message", [(errno.EROFS, "Read-only file system"),
                                            (errno.ENOSPC, "No space left on device")])
def test_a_read_only_or_full_disk_at_the_lock_is_one_line(tmp_path, monkeypatch, fault, message):
    from rctad.utils import rundir
    from rctad.corrupt_export import ExportRequest, run_export
    real_open, real_write = os.open, os.write

    def failing(*a):
        raise OSError(fault, os.strerror(fault))
    if fault == errno.EROFS:
        monkeypatch.setattr(rundir.os, "open", lambda path, *a: failing() if str(path).endswith(".lock") else real_open(path, *a))
    else:
        monkeypatch.setattr(rundir.os, "write", lambda fd, data: failing())
    with pytest.raises(UserError, match=f"--out '.*x' cannot be written \\({message}\\)"):
        run_export(ExportRequest(dataroot=None, version=None, split=None, out=str(tmp_path / "x"), type="Fog"))
    assert list(tmp_path.iterdir()) == []   # no lock, no staging, no output
    monkeypatch.setattr(rundir.os, "open", real_open)
    monkeypatch.setattr(rundir.os, "write", real_write)


@pytest.mark.parametrize("kw, message", [({"time_budget_s": -5.0}, "--time-budget must be a positive number of seconds"),
                                         ({"time_budget_s": float("nan")}, "--time-budget must be"),
                                         ({"max_steps": -1}, "--max-steps must be a non-negative number")])
def test_train_refuses_negative_budgets_before_any_work(tmp_path, kw, message):
    from rctad.config import build_config
    from rctad.train.loop import train
    with pytest.raises(UserError, match=message):
        train(build_config("tiny"), tmp_path / "run", show_progress=False, **kw)
    assert list(tmp_path.iterdir()) == []


def test_duplicate_cameras_are_refused():
    from rctad.corruptions.schedule import Schedule
    with pytest.raises(UserError, match="camera 'CAM_FRONT' is named twice"):
        Schedule.parse("motion_blur", "3", cameras="CAM_FRONT,CAM_FRONT")
    with pytest.raises(UserError, match="named twice"):
        Schedule.parse("motion_blur", "3", cameras="CAM_FRONT,0")


def test_report_refuses_staging_folders(tmp_path):
    from rctad.reports.markdown import write_report
    for name in (".run.partial-123", ".run.old-9"):
        staged = tmp_path / name
        staged.mkdir()
        (staged / "metrics.json").write_text('{"detection": {"mAP": 0.1}}')
        with pytest.raises(UserError, match="a hidden staging folder"):
            write_report([staged], tmp_path / "r.md")
    assert not (tmp_path / "r.md").exists()


def test_the_run_lock_is_reentrant_and_released(tmp_path):
    from rctad.utils.rundir import exclusive_writer, run_directory
    out = tmp_path / "run"
    with exclusive_writer(out):
        with run_directory(out) as staged:   # the command's own lock does not refuse its own writing
            (staged / "m.json").write_text("{}")
        assert (tmp_path / ".run.lock").read_text() == str(os.getpid())
    assert not (tmp_path / ".run.lock").exists() and (out / "m.json").is_file()


def test_a_second_eval_is_refused_at_once_naming_the_first(tmp_path):
    """The issue's concurrent evals: the first command holds --out's lock from its start (here a process
    that took it as `rctad eval` does, then waits); a second `rctad eval --out SAME` is refused within
    5 s, naming the first's pid, and writes nothing."""
    out = tmp_path / "run"
    first = subprocess.Popen([sys.executable, "-c", "import sys, time; from rctad.utils.rundir import hold_run_lock; "
                              f"hold_run_lock({str(out)!r}); print('held', flush=True); time.sleep(120)"],
                             stdout=subprocess.PIPE, text=True)
    try:
        assert first.stdout.readline().strip() == "held"
        t0 = time.monotonic()
        second = subprocess.run([sys.executable, "-m", "rctad", "eval", "--out", str(out), "--device", "cpu"],
                                capture_output=True, text=True, timeout=120)
        elapsed = time.monotonic() - t0
    finally:
        first.kill()
        first.wait()
    one_line_exit_2(second.returncode, second.stderr, f"another rctad process (pid {first.pid})")
    assert elapsed < 5.0, elapsed
    assert not out.exists()
