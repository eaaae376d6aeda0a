"""`rctad eval` under lag / extrinsic: the in-loader fault and `--images-from` on the export of the
same schedule give the same metrics and flags, and the model really gets the perturbed input."""
import dataclasses

import numpy as np
import pytest

from conftest import EVAL_TASKS, small_overrides
from rctad.config import parse_sets
from rctad.corrupt_export import ExportRequest, run_export
from rctad.corruptions.schedule import Schedule

TASKS = EVAL_TASKS


@pytest.fixture(scope="module")
def base(small_eval_base):
    return small_eval_base


@pytest.fixture(scope="module")
def clean(base, tmp_path_factory):
    from rctad.evaluation.runner import evaluate
    return evaluate(dataclasses.replace(base, out=tmp_path_factory.mktemp("clean") / "run"))


def _flags(run_dir):
    return [line.rsplit(",", 1)[1] for line in (run_dir / "reliability.csv").read_text().splitlines()[1:]]


@pytest.mark.parametrize("kind, severity, frames, cameras", [
    ("lag", "2", "bursts:3:4", "k:3"),
    ("extrinsic", "5", "0.5", "k:2:frame"),
])
def test_in_loader_equals_images_from_the_export(base, clean, small_dataroot, tmp_path, kind, severity, frames, cameras):
    from rctad.evaluation.runner import evaluate
    seed = 3
    (folder,) = run_export(ExportRequest(dataroot=str(small_dataroot), version="v1.0-mini", split="synth_val",
                                         out=str(tmp_path / "c"), type=kind, severity=severity, frames=frames,
                                         cameras=cameras, seed=seed))
    schedule = Schedule.parse(kind, severity, frames, cameras, seed)
    a = evaluate(dataclasses.replace(base, out=tmp_path / "loader", corruption=schedule))
    b = evaluate(dataclasses.replace(base, out=tmp_path / "export", images_from=folder))
    for task in TASKS:
        assert a[task] == b[task], task
    assert _flags(tmp_path / "loader") == _flags(tmp_path / "export")
    assert "1" in _flags(tmp_path / "loader") and "0" in _flags(tmp_path / "loader")
    assert a["detection"] != clean["detection"] or a["planning"] != clean["planning"]   # the fault reached the model


def test_the_stream_hands_the_model_the_perturbed_calibration(small_dataroot):
    from rctad.config import build_config
    from rctad.data.build import load_records
    from rctad.pipeline import build_eval_stream
    cfg = build_config("tiny", overrides=parse_sets(small_overrides(small_dataroot)))
    records = load_records(small_dataroot, "v1.0-mini", "synth_val", cfg.data)
    schedule = Schedule.parse("extrinsic", "3", cameras="CAM_BACK", seed=1)
    for rec, batch in zip(records, build_eval_stream(cfg, small_dataroot, records, corruption=schedule)):
        got, true = batch["cam_to_ego"][0].numpy(), rec.cam_to_ego.astype(np.float32)
        assert np.array_equal(np.delete(got, 3, axis=0), np.delete(true, 3, axis=0))
        assert not np.allclose(got[3], true[3], atol=1e-4)
        assert batch["corrupted"][0].tolist() == [False, False, False, True, False, False]
