"""`rctad corrupt export`: nuScenes-C layout, links, manifest = schedule, resume after a kill with the
same bytes, one-line refusals with exit 2 and nothing written; the single-image command unchanged."""
import csv
import os
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from rctad.corrupt_export import ExportRequest, run_export
from rctad.corruptions import export as export_mod
from rctad.corruptions.schedule import Schedule, apply_schedule
from rctad.errors import UserError


def _req(root, out, **kw):
    return ExportRequest(dataroot=str(root), version="v1.0-mini", split=kw.pop("split", "synth_val"), out=str(out), **kw)


def _rows(folder):
    with open(folder / "manifest.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _tree(folder: Path) -> dict:
    """relative path -> ('link', target) or ('file', bytes), for every entry under folder."""
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = str(p.relative_to(folder))
        if p.is_symlink():
            out[rel] = ("link", os.readlink(p))
        elif p.is_file():
            out[rel] = ("file", p.read_bytes())
    return out


def test_frame_lost_layout_links_and_manifest_equal_the_schedule(small_dataroot, tmp_path):
    (folder,) = run_export(_req(small_dataroot, tmp_path / "c", type="FrameLost", severity="mid", seed=3))
    assert folder == tmp_path / "c" / "FrameLost" / "mid" and not list((tmp_path / "c").glob(".partial*"))
    rows = _rows(folder)
    assert len(rows) == 8 * 6 and {r["camera"] for r in rows} == {p.name for p in folder.iterdir() if p.is_dir()}
    # the same decision as our frame_lost at severity 4 (p = 4/6) under the same seed
    sched = Schedule.parse("frame_lost", "4", seed=3)
    for frame in range(8):
        imgs = [np.full((4, 4, 3), 100, np.uint8) for _ in range(6)]
        _, flags = apply_schedule(imgs, sched, rows[0]["scene"], frame, 8)
        assert [r["corrupted"] == "1" for r in rows[6 * frame:6 * frame + 6]] == flags
    assert 0 < sum(r["corrupted"] == "1" for r in rows) < len(rows)
    for r in rows:
        path = folder / r["file"]
        if r["corrupted"] == "1":
            assert not path.is_symlink() and cv2.imread(str(path)).max() == 0 and r["type"] == "FrameLost"
        else:
            assert path.is_symlink() and Path(os.readlink(path)).parent.name == r["camera"]
            assert Path(os.readlink(path)).is_relative_to(small_dataroot.resolve())


def test_stuck_links_to_the_repeated_frame(small_dataroot, tmp_path):
    (folder,) = run_export(_req(small_dataroot, tmp_path / "c", type="stuck", severity="5", frames="bursts:2:4",
                                cameras="CAM_FRONT"))
    assert folder.name == "5" and folder.parent.name == "stuck"
    rows = [r for r in _rows(folder) if r["camera"] == "CAM_FRONT"]
    hits = [int(r["frame"]) for r in rows if r["corrupted"] == "1"]
    assert hits
    for f in hits:
        target = Path(os.readlink(folder / rows[f]["file"]))
        assert target.name != Path(rows[f]["file"]).name  # an earlier frame's file, not its own


class _Kill(Exception):
    pass


def test_killed_export_resumes_to_the_same_bytes(small_dataroot, tmp_path, monkeypatch):
    kw = dict(type="Snow,CameraCrash", severity="easy", split="synth_train", seed=1)
    full = run_export(_req(small_dataroot, tmp_path / "full", **kw))
    real_write, calls = export_mod._write_jpeg, []

    def dying_write(path, image):
        calls.append(path)
        if len(calls) == 13:  # in the middle of the second scene of Snow
            raise _Kill()
        real_write(path, image)
    monkeypatch.setattr(export_mod, "_write_jpeg", dying_write)
    with pytest.raises(_Kill):
        run_export(_req(small_dataroot, tmp_path / "cut", **kw))
    assert not (tmp_path / "cut" / "Snow").exists() and (tmp_path / "cut" / ".partial-Snow-easy").is_dir()
    monkeypatch.setattr(export_mod, "_write_jpeg", real_write)
    resumed = run_export(_req(small_dataroot, tmp_path / "cut", **kw))
    for a, b in zip(full, resumed):
        ta, tb = _tree(a), _tree(b)
        assert ta.keys() == tb.keys() and ta == tb, a
    assert not list((tmp_path / "cut").glob(".partial*"))
    again = run_export(_req(small_dataroot, tmp_path / "cut", **kw))  # complete: left alone
    assert [_tree(f) for f in again] == [_tree(f) for f in resumed]
    with pytest.raises(UserError, match="other settings"):
        run_export(_req(small_dataroot, tmp_path / "cut", **{**kw, "seed": 2}))


def _main(argv, monkeypatch):
    from rctad.cli.app import main
    monkeypatch.setattr(sys, "argv", ["rctad", *argv])
    with pytest.raises(SystemExit) as exc:
        main()
    return exc.value.code


@pytest.mark.parametrize("extra, needle", [
    (["--type", "Rain"], "unknown corruption 'Rain'"),
    (["--type", "fog", "--severity", "7"], "severity 7 is not valid"),
    (["--type", "Fog", "--severity", "extreme"], "easy, mid, hard"),
    (["--type", "Fog", "--frames", "0.5"], "fixed frame and camera rules"),
    (["--type", "Fog", "--split", "nope"], "unknown split 'nope'"),
    (["--type", "Fog", "--seed", "-1"], "non-negative"),
])
def test_bad_export_input_is_one_line_exit_2_nothing_written(small_dataroot, tmp_path, monkeypatch, capsys, extra, needle):
    out = tmp_path / "x"
    code = _main(["corrupt", "export", "--dataroot", str(small_dataroot), "--version", "v1.0-mini",
                  "--split", "synth_val", "--out", str(out), *extra], monkeypatch)
    err = capsys.readouterr().err
    assert code == 2 and needle in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_out_inside_the_dataroot_and_missing_dataroot_are_refused(small_dataroot, tmp_path):
    with pytest.raises(UserError, match="inside the dataroot"):
        run_export(_req(small_dataroot, small_dataroot / "c", type="Fog"))
    assert not (small_dataroot / "c").exists()
    with pytest.raises(UserError, match="not a directory"):
        run_export(_req(tmp_path / "none", tmp_path / "c", type="Fog"))
    assert not (tmp_path / "c").exists()


def test_single_image_command_still_works(tmp_path, monkeypatch, capsys):
    img = tmp_path / "a.png"
    cv2.imwrite(str(img), np.full((32, 48, 3), 120, np.uint8))
    assert _main(["corrupt", str(img), "--type", "brightness", "--severity", "2", "--out", str(tmp_path / "b.png")],
                 monkeypatch) == 0
    from rctad.corruptions import corrupt
    assert np.array_equal(cv2.imread(str(tmp_path / "b.png")), corrupt(cv2.imread(str(img)), "brightness", 2))
    assert _main(["corrupt", "--list"], monkeypatch) == 0 and "camera_crash" in capsys.readouterr().out


def test_a_severity_ramp_reaches_the_export_command(small_dataroot, tmp_path, monkeypatch):
    """`--severity ramp:A:B` is a command-line form (of `rctad corrupt export`): the applied level climbs
    from A at a scene's first frame to B at its last, as SeverityRule says."""
    from rctad.corruptions.schedule import SeverityRule
    assert _main(["corrupt", "export", "--dataroot", str(small_dataroot), "--version", "v1.0-mini", "--split",
                  "synth_val", "--out", str(tmp_path / "c"), "--type", "gaussian_noise", "--severity", "ramp:1:5",
                  "--cameras", "CAM_FRONT"], monkeypatch) == 0
    rows = [r for r in _rows(tmp_path / "c" / "gaussian_noise" / "ramp-1-5") if r["camera"] == "CAM_FRONT"]
    assert [int(r["severity"]) for r in rows] == [SeverityRule(1, 5).at(int(r["frame"]), 8) for r in rows]
    assert rows[0]["severity"] == "1" and rows[-1]["severity"] == "5"
