"""`rctad eval --images-from`: an exported folder evaluates to the same metrics as the in-loader
corruption with the same seed, for the types where both compute the same images (crash, lost, stuck:
black images and repeated or clean files, so JPEG and resize order cannot differ), the manifest's
flags reach reliability.csv, a root of level folders gives a grid with the published-baseline block,
and folders that are not nuScenes-C layout are refused in one line."""
import dataclasses
import json

import pytest

from conftest import EVAL_TASKS
from rctad.corrupt_export import ExportRequest, run_export
from rctad.corruptions import nuscenes_c
from rctad.corruptions.schedule import Schedule
from rctad.errors import UserError

TASKS = EVAL_TASKS


@pytest.fixture(scope="module")
def base(small_eval_base):
    return small_eval_base


def _export(root, out, **kw):
    return run_export(ExportRequest(dataroot=str(root), version="v1.0-mini", split="synth_val", out=str(out), **kw))


def _flags(run_dir):
    return [line.rsplit(",", 1)[1] for line in (run_dir / "reliability.csv").read_text().splitlines()[1:]]


def _same_run(base, tmp_path, tag, schedule, folder):
    from rctad.evaluation.runner import evaluate
    a = evaluate(dataclasses.replace(base, out=tmp_path / f"{tag}-loader", corruption=schedule))
    b = evaluate(dataclasses.replace(base, out=tmp_path / f"{tag}-export", images_from=folder))
    # each run records what was done to its images: the schedule's record, or the level folder's
    assert a["run"]["corruption"] == schedule.record()
    assert b["run"]["corruption"]["level"] == folder.name and b["run"]["corruption"]["type"] == folder.parent.name
    for task in TASKS:
        assert a[task] == b[task], (tag, task)
    assert _flags(tmp_path / f"{tag}-loader") == _flags(tmp_path / f"{tag}-export"), tag
    return b


@pytest.mark.parametrize("folder", ["CameraCrash", "FrameLost"])
def test_nuscenes_c_sensor_levels_equal_in_loader(base, small_dataroot, tmp_path, folder):
    seed = 5
    for level, ours in zip(nuscenes_c.LEVEL_NAMES, (2, 4, 5)):
        (path,) = _export(small_dataroot, tmp_path / "c", type=folder, severity=level, seed=seed)
        if folder == "FrameLost":    # RoboBEV's p = s/6 is our frame_lost at severity s, same pixel seed
            schedule = Schedule.parse("frame_lost", str(ours), seed=seed)
        else:                        # the export's crashed cameras as a fixed camera subset
            cams = ",".join(map(str, sorted(nuscenes_c.crashed_cameras(folder, level, seed))))
            schedule = Schedule.parse("camera_crash", "3", cameras=cams, seed=seed)
        _same_run(base, tmp_path, f"{folder}-{level}", schedule, path)


def test_our_sensor_family_with_bursts_equals_in_loader(base, small_dataroot, tmp_path):
    kw = dict(type="sensor", severity="4", frames="bursts:3:4", cameras="k:3", seed=2)
    (path,) = _export(small_dataroot, tmp_path / "c", **kw)
    schedule = Schedule.parse(kw["type"], kw["severity"], kw["frames"], kw["cameras"], kw["seed"])
    metrics = _same_run(base, tmp_path, "sensor", schedule, path)
    assert metrics["run"]["images_from"] == str(path.resolve())
    assert "1" in _flags(tmp_path / "sensor-export") and "0" in _flags(tmp_path / "sensor-export")


def test_a_root_gives_a_grid_with_the_published_baseline(base, small_dataroot, tmp_path):
    from rctad.evaluation.nuscenes_c import evaluate_images_from, format_published
    _export(small_dataroot, tmp_path / "c", type="FrameLost", severity="easy")
    out = tmp_path / "grid"
    rob = evaluate_images_from(dataclasses.replace(base, out=out), tmp_path / "c")
    assert set(json.loads((out / "grid.json").read_text())["conditions"]) == {"clean", "FrameLost-easy"}
    pub = json.loads((out / "robustness.json").read_text())["published_baseline"]
    assert pub == rob["published_baseline"] and pub["baseline"]["model"] == "DETR3D"
    row = pub["per_corruption"]["FrameLost"]
    nds = json.loads((out / "FrameLost-easy" / "metrics.json").read_text())["detection"]["NDS"]
    assert row["baseline_NDS"] == 0.3437 and row["CE_percent"] == pytest.approx(100 * (1 - nds) / (1 - 0.3437))
    assert pub["comparable"] is False and "synthetic" in pub["note"] and "NOT comparable" in format_published(pub)
    from rctad.reports.markdown import write_report
    md = write_report([out], tmp_path / "report.md", include_paper=False).read_text()
    pct = {k: "-" if pub[k] is None else f"{pub[k]:.2f}" for k in ("mCE_percent", "mRR_percent")}   # RR: None at clean NDS 0
    assert f"nuScenes-C: mCE {pct['mCE_percent']} / mRR {pct['mRR_percent']}" in md and "DETR3D" in md


def test_folders_that_are_not_nuscenes_c_layout_are_refused(base, small_dataroot, tmp_path):
    from rctad.data.build import load_records
    from rctad.data.images_from import check_folder
    records = load_records(small_dataroot, "v1.0-mini", "synth_val")
    (tmp_path / "plain").mkdir()
    with pytest.raises(UserError, match="not nuScenes-C layout"):
        check_folder(tmp_path / "plain", records)
    (tmp_path / "plain" / "CAM_FRONT").mkdir()
    with pytest.raises(UserError, match="lacks CAM_FRONT/"):
        check_folder(tmp_path / "plain", records)
    from rctad.evaluation.nuscenes_c import evaluate_images_from
    with pytest.raises(UserError, match="not nuScenes-C layout"):
        evaluate_images_from(base, tmp_path / "plain" / "CAM_FRONT")
