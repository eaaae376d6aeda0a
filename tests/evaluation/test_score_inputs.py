"""`rctad score` on another system's outputs: a folder with only some tasks, lidar-frame plans, and one
clear refusal (exit 2, one line) per bad input."""
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from conftest import HANDMADE_VERSION as V
from rctad.data.build import load_records
from rctad.errors import UserError
from rctad.evaluation.scoring import score_predictions
from rctad.evaluation.protocols.scene import ego_future_in_lidar, load_scenes

SPLIT = "hand_all"


@pytest.fixture(scope="module")
def records(handmade_dataroot):
    return load_records(handmade_dataroot, V, SPLIT, use_cache=False)


def write_plans(folder, rows):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "planning.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return folder


def gt_rows(records, handmade_dataroot):
    """Every sample's GT future in the lidar frame (6 x 2; zero-padded past the scene end), as a converted
    prediction of another system would be written."""
    scenes = load_scenes(records, handmade_dataroot, V)
    rows = []
    for scene in scenes.values():
        for k, s in enumerate(scene.samples):
            gt, _ = ego_future_in_lidar(scene, k)
            rows.append({"sample_token": s.token, "plan": gt.tolist(), "frame": "lidar"})
    return rows


def test_planning_only_folder_in_the_lidar_frame_scores_all_protocols(tmp_path, records, handmade_dataroot):
    d = write_plans(tmp_path / "p", gt_rows(records, handmade_dataroot))
    m = score_predictions(d, records, handmade_dataroot, V, SPLIT, protocols=("vad", "uniad", "sparsedrive"),
                          allow_missing=False)
    assert m["detection"] is None and m["motion"] is None and m["planning"] is None  # lidar rows: not ego-frame
    for name in ("vad", "uniad", "sparsedrive"):
        block = m["protocols"]["planning"][name]
        assert block["L2"]["3s"] == pytest.approx(0.0, abs=1e-9), name
        assert block["protocol"] and block["reference"]
    assert m["inputs"]["missing_samples"] == {"planning.jsonl": 0}


@pytest.mark.parametrize("mutate, message", [
    (lambda rows: rows + [dict(rows[0])], "appears twice"),
    (lambda rows: rows[:1] + [{**rows[1], "sample_token": "nosuch"}] + rows[2:], "not in the split"),
    (lambda rows: [{**rows[0], "plan": rows[0]["plan"][:4]}] + rows[1:], "plan: List should have at least 6 items, not 4"),
    (lambda rows: [{**rows[0], "plan": [[float("nan"), 0.0]] * 6}] + rows[1:], "plan[0][0]: Input should be a finite number (got NaN)"),
    (lambda rows: [{**rows[0], "frame": "global"}] + rows[1:], """frame: Input should be 'ego' or 'lidar' (got "global")"""),
    (lambda rows: rows[1:], "have no row"),
])
def test_bad_plans_are_refused(tmp_path, records, handmade_dataroot, mutate, message):
    d = write_plans(tmp_path / "p", mutate(gt_rows(records, handmade_dataroot)))
    with pytest.raises(UserError, match=re.escape(message)):
        score_predictions(d, records, handmade_dataroot, V, SPLIT, allow_missing=False)


def test_allow_missing_scores_the_rest_and_counts(tmp_path, records, handmade_dataroot):
    d = write_plans(tmp_path / "p", gt_rows(records, handmade_dataroot)[3:])
    m = score_predictions(d, records, handmade_dataroot, V, SPLIT, protocols=("uniad",), allow_missing=True)
    assert m["inputs"]["missing_samples"]["planning.jsonl"] == 3
    assert m["protocols"]["planning"]["uniad"]["num_missing"] == 3


def test_bad_motion_is_refused(tmp_path, records, handmade_dataroot):
    d = tmp_path / "m"
    d.mkdir()
    rows = [{"sample_token": r.token, "agents": []} for r in records]
    rows[0]["agents"] = [{"center": [1.0, 2.0], "score": 0.5, "label": "car", "trajectories": [[[0.0, 0.0]] * 6] * 6}]
    (d / "motion.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    with pytest.raises(UserError, match=r"agents\[0\]\.trajectories\[0\]: List should have at least 12 items, not 6"):
        score_predictions(d, records, handmade_dataroot, V, SPLIT, protocols=("sparsedrive",))


def test_cli_refusal_is_one_line_exit_2(tmp_path, records, handmade_dataroot):
    d = write_plans(tmp_path / "p", gt_rows(records, handmade_dataroot)[1:])
    cmd = [sys.executable, "-m", "rctad", "score", str(d), "--dataroot", str(handmade_dataroot), "--version", V,
           "--split", SPLIT, "--protocol", "vad,uniad"]
    bad = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0 and "--allow-missing" in bad.stderr
    ok = subprocess.run(cmd + ["--allow-missing"], capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0, ok.stderr
    assert "planning by protocol" in ok.stdout and "vad" in ok.stdout and "uniad" in ok.stdout


def _write_mapping(folder, records, polyline):
    folder.mkdir(parents=True, exist_ok=True)
    rows = [{"sample_token": r.token, "polylines": [polyline] if i == 0 else []} for i, r in enumerate(records)]
    (folder / "mapping.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return folder


@pytest.mark.parametrize("polyline, message", [
    ({"label": "river", "score": 0.5, "points": [[0, 0], [1, 1]]}, "polylines\\[0\\].label: Input should be 'ped_crossing', 'divider' or 'boundary' \\(got \"river\"\\)"),
    ({"label": 7, "score": 0.5, "points": [[0, 0], [1, 1]]}, "polylines\\[0\\].label: .* \\(got 7\\)"),
    ({"label": "divider", "score": 0.5, "points": [[0, 0]]}, r"polylines\[0\].points: List should have at least 2 items, not 1"),
    ({"label": "divider", "score": float("inf"), "points": [[0, 0], [1, 1]]}, r"polylines\[0\].score: Input should be a finite number \(got Infinity\)"),
    ({"label": "divider", "score": "high", "points": [[0, 0], [1, 1]]}, r"polylines\[0\].score: Input should be a valid number \(got \"high\"\)"),
])
def test_bad_map_polylines_are_refused(tmp_path, records, handmade_dataroot, polyline, message):
    d = _write_mapping(tmp_path / "m", records, polyline)
    with pytest.raises(UserError, match=message):
        score_predictions(d, records, handmade_dataroot, V, SPLIT)


def _write_seg(folder, **arrays):
    folder.mkdir(parents=True, exist_ok=True)
    np.savez(folder / "segmentation.npz", **arrays)
    return folder


def test_bad_segmentation_archives_are_refused(tmp_path, records, handmade_dataroot):
    tokens = np.array([r.token for r in records])
    masks = np.zeros((len(records), 6, 8, 8), np.uint8)
    grid = np.array([51.2, 8, 8])
    (tmp_path / "g").mkdir()
    (tmp_path / "g" / "segmentation.npz").write_bytes(b"PK\x03\x04 not a zip at all")
    cases = {tmp_path / "g": "is not a segmentation archive",
             _write_seg(tmp_path / "k", tokens=tokens, pred=masks): "is not a segmentation archive",
             _write_seg(tmp_path / "s", tokens=tokens[:2], pred=masks, grid=grid): "do not fit",
             _write_seg(tmp_path / "v", tokens=tokens, pred=masks + 3, grid=grid): "masks of 0 / 1",
             _write_seg(tmp_path / "f", tokens=tokens, pred=masks.astype(np.float32), grid=grid): "masks of 0 / 1",
             _write_seg(tmp_path / "d", tokens=np.concatenate([tokens[:1], tokens[:-1]]), pred=masks, grid=grid):
                 "appears twice",
             _write_seg(tmp_path / "u", tokens=np.array(["nosuch", *tokens[1:]]), pred=masks, grid=grid):
                 "not in the split"}
    for folder, message in cases.items():
        with pytest.raises(UserError, match=message):
            score_predictions(folder, records, handmade_dataroot, V, SPLIT)
