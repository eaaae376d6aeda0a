"""RoboBEV's 8 nuScenes-C types in the loader (`rctad eval --corrupt Fog --severity mid`) equal the
export read back with `--images-from`, with the same seed: the images handed to the model and the
corrupted flags (= the manifest's) at all 24 levels and two network sizes (one with a libjpeg-reduced
decode), full metrics and robustness tables for a few levels, and a clean image cache after it."""
import csv
import dataclasses
import json

import pytest
import torch

from conftest import EVAL_TASKS, small_overrides
from rctad.config import build_config, parse_sets
from rctad.corrupt_export import ExportRequest, run_export
from rctad.corruptions import nuscenes_c
from rctad.corruptions.nuscenes_c import NuScenesCLevel

SEED = 3
LEVELS = [(t, lv) for t in nuscenes_c.FOLDERS for lv in nuscenes_c.LEVEL_NAMES]
NETWORK_HW = "32,96"   # stored 180x320: the loader decodes at libjpeg reduction 2 (the metrics test: 1, at 64x176)
TASKS = EVAL_TASKS


def _export(root, out, **kw):
    return run_export(ExportRequest(dataroot=str(root), version="v1.0-mini", split="synth_val", out=str(out),
                                    seed=SEED, **kw))


@pytest.fixture(scope="module")
def exported(small_dataroot, tmp_path_factory):
    out = tmp_path_factory.mktemp("nuscenes-c")
    _export(small_dataroot, out, type="nuscenes-c", severity="all")
    return out


@pytest.fixture(scope="module")
def stream(small_dataroot):
    """(cfg, records, clean images) of the split at the micro network size."""
    from rctad.pipeline import split_records
    cfg = build_config("tiny", overrides=parse_sets(small_overrides(small_dataroot, [f"data.image_hw={NETWORK_HW}"])))
    records = split_records(cfg, small_dataroot, "synth_val")
    return cfg, records, _play(cfg, small_dataroot, records)[0]


def _play(cfg, dataroot, records, **kw):
    from rctad.pipeline import build_eval_stream
    batches = list(build_eval_stream(cfg, dataroot, records, **kw))
    return (torch.cat([b["images"] for b in batches]), torch.cat([b["corrupted"] for b in batches]),
            [t for b in batches for t in b["sample_token"]])


def _manifest(folder):
    with open(folder / "manifest.csv", newline="") as fh:
        return {(r["sample_token"], r["camera"]): r["corrupted"] == "1" for r in csv.DictReader(fh)}


@pytest.mark.parametrize("type_,level", LEVELS, ids=[f"{t}-{lv}" for t, lv in LEVELS])
def test_loader_images_and_flags_equal_the_export(exported, stream, small_dataroot, type_, level):
    from rctad.config import CAMERAS
    from rctad.data.images_from import images_from
    cfg, records, clean = stream
    folder = exported / type_ / level
    ours, ours_flags, tokens = _play(cfg, small_dataroot, records, corruption=NuScenesCLevel(type_, level, SEED))
    recs, hook = images_from(folder, records)
    theirs, their_flags, _ = _play(cfg, small_dataroot, recs, hook=hook)
    assert torch.equal(ours, theirs)                         # the images handed to the model
    assert torch.equal(ours_flags, their_flags)
    manifest = _manifest(folder)
    assert ours_flags.tolist() == [[manifest[(t, c)] for c in CAMERAS] for t in tokens]
    assert ours_flags.any()                                  # the level corrupts something ...
    changed = (ours != clean).flatten(2).any(2)              # (N, 6): cameras whose pixels differ from clean
    assert torch.equal(changed, ours_flags)                  # ... exactly the flagged cameras
    assert torch.equal(_play(cfg, small_dataroot, records)[0], clean)   # the image cache still holds clean images


def test_metrics_and_robustness_equal_the_images_from_grid(small_checkpoint, small_dataroot, tmp_path):
    from rctad.evaluation.grid import evaluate_grid
    from rctad.evaluation.grid_spec import grid_spec
    from rctad.evaluation.nuscenes_c import evaluate_images_from
    from rctad.evaluation.request import EvalRequest
    sets = {k: v for k, v in parse_sets(small_overrides(small_dataroot)).items() if k.startswith("data.")}
    base = EvalRequest(checkpoint=small_checkpoint, out=tmp_path / "x", overrides=sets, split="synth_val", seed=SEED)
    picks = (("CameraCrash", "hard"), ("Snow", "easy"))     # black + clean cameras; a pixel type with its draws
    for type_, level in picks:
        _export(small_dataroot, tmp_path / "c", type=type_, severity=level)
    spec = grid_spec(",".join(f"{t}:{lv}" for t, lv in picks), None)
    loader = evaluate_grid(dataclasses.replace(base, out=tmp_path / "loader"), spec)
    export = evaluate_images_from(dataclasses.replace(base, out=tmp_path / "export"), tmp_path / "c")
    assert loader == export and loader["published_baseline"]["per_corruption"].keys() == {t for t, _ in picks}
    grids = [json.loads((tmp_path / d / "grid.json").read_text())["conditions"] for d in ("loader", "export")]
    assert grids[0].keys() == grids[1].keys() == {"clean", *(f"{t}-{lv}" for t, lv in picks)}
    for tag, cond in grids[0].items():
        theirs = dict(grids[1][tag]["corruption"] or {})
        theirs.pop("images_from", None)
        assert cond["corruption"] == (theirs or None), tag
        a, b = (json.loads((tmp_path / d / tag / "metrics.json").read_text()) for d in ("loader", "export"))
        for task in TASKS:
            assert a[task] == b[task], (tag, task)
        assert _flags(tmp_path / "loader" / tag) == _flags(tmp_path / "export" / tag), tag


def _flags(run_dir):
    return [line.rsplit(",", 1)[1] for line in (run_dir / "reliability.csv").read_text().splitlines()[1:]]
