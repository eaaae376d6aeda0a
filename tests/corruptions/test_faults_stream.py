"""New fault types added as registry rows alone reach every consumer (issue 36): the eval stream (pixels
in the hook, timing and calibration in the records), the export (files, links, tables, manifest) and
`rctad eval --corrupt` itself, where the severity is checked once for the run, not per image. The
rows and their functions are tests/corruptions/test_rules_faults.py's."""
from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import pytest
import torch

from conftest import small_overrides
from rctad.config import build_config, parse_sets
from rctad.corruptions import registry
from rctad.corruptions.schedule import Schedule
from test_rules_faults import CALIBRATION_ROW, PIXEL_ROW, TIMING_ROW


@pytest.fixture(scope="module")
def rows():
    for row in (PIXEL_ROW, TIMING_ROW, CALIBRATION_ROW):
        registry.register(row)
    yield
    for row in (PIXEL_ROW, TIMING_ROW, CALIBRATION_ROW):
        registry.unregister(row.name)


@pytest.fixture(scope="module")
def setup(small_dataroot):
    from rctad.data.build import load_records
    cfg = build_config("tiny", overrides=parse_sets(small_overrides(small_dataroot)))
    return cfg, load_records(small_dataroot, "v1.0-mini", "synth_val", cfg.data)


def _stream(setup, root, schedule=None):
    from rctad.pipeline import build_eval_stream
    cfg, records = setup
    return list(build_eval_stream(cfg, root, records, corruption=schedule))


def test_the_stream_applies_a_pixel_row(rows, setup, small_dataroot):
    from rctad.evaluation.grid_spec import grid_spec
    spec = grid_spec("fake_xor", "3", frames="bursts:2:4", cameras="k:2")   # what `rctad eval --corrupt` parses
    schedule = spec.schedule(*spec.conditions()[0], 4)
    clean, bad = _stream(setup, small_dataroot), _stream(setup, small_dataroot, schedule)
    for i, (a, b) in enumerate(zip(clean, bad)):
        hit = [schedule.decide(b["scene_name"][0], i, c, 8) is not None for c in range(6)]
        assert b["corrupted"][0].tolist() == hit
        for c in range(6):
            assert torch.equal(a["images"][0, c], b["images"][0, c]) != hit[c]
    assert any(b["corrupted"].any() for b in bad) and not all(b["corrupted"].all() for b in bad)


def test_the_stream_and_the_export_apply_a_timing_and_a_calibration_row(rows, setup, small_dataroot, tmp_path):
    from rctad.corrupt_export import ExportRequest, run_export
    clean = _stream(setup, small_dataroot)
    timing = Schedule.parse("fake_first", "2", cameras="CAM_BACK")
    for i, b in enumerate(_stream(setup, small_dataroot, timing)):          # camera 3 shows the scene's first frame
        assert torch.equal(b["images"][0, 3], clean[0]["images"][0, 3])
        assert torch.equal(b["images"][0, :3], clean[i]["images"][0, :3]) and b["corrupted"][0].tolist() == [False] * 3 + [i > 0] + [False] * 2
    calibration = Schedule.parse("fake_shift", "4", cameras="CAM_FRONT", seed=2)
    for i, b in enumerate(_stream(setup, small_dataroot, calibration)):
        assert torch.equal(b["images"], clean[i]["images"]) and b["corrupted"][0].tolist() == [True] + [False] * 5
        assert not torch.equal(b["cam_to_ego"][0, 0], clean[i]["cam_to_ego"][0, 0])
        assert torch.equal(b["cam_to_ego"][0, 1:], clean[i]["cam_to_ego"][0, 1:])
    kw = dict(dataroot=str(small_dataroot), version="v1.0-mini", split="synth_val", out=str(tmp_path / "x"))
    (first,) = run_export(ExportRequest(type="fake_first", severity="2", cameras="CAM_BACK", **kw))
    (shift,) = run_export(ExportRequest(type="fake_shift", severity="4", cameras="CAM_FRONT", seed=2, **kw))
    rows_ = list(csv.DictReader(open(first / "manifest.csv", newline="")))
    back = [r for r in rows_ if r["camera"] == "CAM_BACK"]
    targets = {Path(os.readlink(first / r["file"])) for r in back}
    assert len(targets) == 1 and [r["type"] for r in back] == [""] + ["fake_first"] * 7   # links to frame 0's file
    assert (shift / "v1.0-mini" / "calibrated_sensor.json").is_file()                      # the tables of a calibration fault
    rows_ = list(csv.DictReader(open(shift / "manifest.csv", newline="")))
    assert {(r["camera"], r["type"], r["severity"]) for r in rows_ if r["corrupted"] == "1"} == {("CAM_FRONT", "fake_shift", "4")}


def test_rctad_eval_corrupt_runs_a_pixel_row_and_checks_its_severity_once(rows, small_checkpoint, small_dataroot,
                                                                          tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from rctad.cli.app import _register, app
    from rctad.corruptions import schedule as schedule_mod
    _register()   # the commands, as `rctad` adds them (once per process)
    calls, images = [], []
    real, on_image = registry.check_severity, type(PIXEL_ROW).on_image

    def counting(severity):
        calls.append(severity)
        return real(severity)

    def counted(self, image, *args, **kw):
        images.append(self.name)
        return on_image(self, image, *args, **kw)
    monkeypatch.setattr(registry, "check_severity", counting)
    monkeypatch.setattr(schedule_mod, "check_severity", counting)
    monkeypatch.setattr(type(PIXEL_ROW), "on_image", counted)
    sets = [a for s in small_overrides(small_dataroot) if s.startswith("data.") for a in ("--set", s)]
    out = tmp_path / "grid"
    res = CliRunner().invoke(app, ["eval", "-c", str(small_checkpoint), *sets, "--corrupt", "fake_xor", "--severity", "3",
                                   "--frames", "bursts:2:4", "--device", "cpu", "--out", str(out)])
    assert res.exit_code == 0, res.output[-3000:]
    grid = json.loads((out / "grid.json").read_text())
    assert set(grid["conditions"]) == {"clean", "fake_xor-s3"}
    run = json.loads((out / "fake_xor-s3" / "metrics.json").read_text())["run"]["corruption"]
    assert (run["type"], run["severity"], run["frames"]) == ("fake_xor", 3, "bursts:2:4")
    flags = [int(r.rsplit(",", 1)[1]) for r in (out / "fake_xor-s3" / "reliability.csv").read_text().splitlines()[1:]]
    assert sum(flags) == 4                                   # 4 of 8 frames in bursts of 2 every 4
    assert images.count("fake_xor") == 4 * 6                 # every camera of those frames went through the row
    assert set(calls) == {3} and len(calls) <= 3             # the level checked as the schedule is made, not per image
