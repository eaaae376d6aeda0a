"""`rctad score` on another system's outputs: a folder with only some tasks, lidar-frame plans, and one
clear refusal (exit 2, one line) per bad input."""
import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import HANDMADE_VERSION as V
from rctad.data.build import load_records
from rctad.errors import UserError
from rctad.evaluation.predictions import score_predictions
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
    (lambda rows: [{**rows[0], "plan": rows[0]["plan"][:4]}] + rows[1:], "shape (4, 2)"),
    (lambda rows: [{**rows[0], "plan": [[float("nan"), 0.0]] * 6}] + rows[1:], "NaN or inf"),
    (lambda rows: [{**rows[0], "frame": "global"}] + rows[1:], "frame 'global'"),
    (lambda rows: rows[1:], "have no row"),
])
def test_bad_plans_are_refused(tmp_path, records, handmade_dataroot, mutate, message):
    d = write_plans(tmp_path / "p", mutate(gt_rows(records, handmade_dataroot)))
    with pytest.raises(UserError, match=message.replace("(", r"\(").replace(")", r"\)")):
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
    with pytest.raises(UserError, match=r"trajectories of shape \(6, 6, 2\)"):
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
