"""Shipped models (rctad/zoo.py, rctad/shipping.py): carding a small checkpoint, resolving it by name,
the probe replay, and the refusals (unknown name, damaged weights, another code version, a card the
weights no longer reproduce); the package's own shipped model against its card."""
import json
import os
import shutil
import subprocess
import sys

import pytest
import torch

from rctad import __version__
from rctad.errors import UserError
from rctad.shipping import compare_probe, ship_model, verify_shipped, write_fp16_weights
from rctad import zoo

ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


@pytest.fixture(scope="module")
def carded(small_checkpoint, tmp_path_factory):
    """A weights folder holding the small checkpoint shipped as 'small-test'."""
    folder = tmp_path_factory.mktemp("weights")
    card = ship_model(small_checkpoint, "small-test", folder, command="pytest", commit="0" * 40, machine="test")
    return folder, card


def _copy(folder, tmp_path):
    dst = tmp_path / "weights"
    shutil.copytree(folder, dst)
    return dst


def test_fp16_weights_halve_floats_and_keep_the_rest(small_checkpoint, tmp_path):
    out = write_fp16_weights(small_checkpoint, tmp_path / "w.pt")
    slim = torch.load(out, weights_only=True)
    full = torch.load(small_checkpoint, weights_only=True)
    assert set(slim) == {"format_version", "model", "config", "stage", "step"}
    for k, v in full["model"].items():
        assert slim["model"][k].dtype == (torch.float16 if v.is_floating_point() else v.dtype), k
        assert torch.equal(slim["model"][k], v.half() if v.is_floating_point() else v), k


def test_card_records_hash_version_fingerprint_and_probe(carded):
    folder, card = carded
    assert card["sha256"] == zoo.sha256_file(folder / "small-test.pt")
    assert card["code_version"] == __version__
    assert card["data"]["fingerprint"]["files"] > 0 and len(card["data"]["fingerprint"]["sha256"]) == 64
    assert len(card["probe"]["outputs"]) == 3 and set(card["probe"]["outputs"][0]) >= {"plan", "det_top10", "seg_mean"}
    assert card["metrics"]["clean"]["NDS"] is not None
    assert (folder / "small-test.md").read_text().startswith("# Model card: small-test")


def test_resolve_by_name_and_verify(carded):
    folder, card = carded
    resolved = zoo.resolve_checkpoint("small-test", folder)
    assert resolved.path == folder / "small-test.pt" and resolved.card.sha256 == card["sha256"]
    assert "sha256 verified" in resolved.why
    assert "3 probe frames match" in verify_shipped("small-test", folder)


def test_unknown_name_lists_the_shipped_ones(carded):
    folder, _ = carded
    with pytest.raises(UserError, match="no shipped model named 'nope' \\(shipped: small-test"):
        zoo.resolve_checkpoint("nope", folder)


def test_damaged_weights_are_refused(carded, tmp_path):
    folder = _copy(carded[0], tmp_path)
    data = bytearray((folder / "small-test.pt").read_bytes())
    data[-10] ^= 0xFF
    (folder / "small-test.pt").write_bytes(bytes(data))
    with pytest.raises(UserError, match="has sha256 .* its card says"):
        zoo.resolve_checkpoint("small-test", folder)


def test_card_of_another_code_version_is_refused(carded, tmp_path):
    folder = _copy(carded[0], tmp_path)
    card = json.loads((folder / "small-test.json").read_text())
    card["code_version"] = "0.0.1"
    (folder / "small-test.json").write_text(json.dumps(card))
    with pytest.raises(UserError, match="carded with rctad 0.0.1, this is rctad"):
        zoo.resolve_checkpoint("small-test", folder)


def test_probe_mismatch_is_reported(carded, tmp_path):
    folder = _copy(carded[0], tmp_path)
    card = json.loads((folder / "small-test.json").read_text())
    card["probe"]["outputs"][1]["plan"][2][0] += 0.01
    (folder / "small-test.json").write_text(json.dumps(card))
    with pytest.raises(UserError, match="frame 1: 'plan' differs by 1.00e-02"):
        verify_shipped("small-test", folder)


def test_compare_probe_boundaries():
    base = [{"plan": [[0.0, 0.0]], "R_final": None}]
    assert compare_probe(base, [{"plan": [[0.002, 0.0]], "R_final": None}], atol=2e-3) == []
    assert compare_probe(base, [{"plan": [[0.0021, 0.0]], "R_final": None}], atol=2e-3)
    assert compare_probe(base, [{"plan": [[0.0, 0.0]], "R_final": 0.5}])      # None vs a value
    assert compare_probe(base, [])                                            # frame count


def test_data_warning_only_when_the_fingerprint_differs(carded, small_dataroot, tmp_path):
    folder, card = carded
    weights = folder / "small-test.pt"
    assert zoo.data_warning(weights, small_dataroot, card["data"]["version"], folder) is None
    other = tmp_path / "other"
    shutil.copytree(small_dataroot, other, ignore=shutil.ignore_patterns(".rctad_cache"))
    first = sorted((other / "samples" / "CAM_FRONT").iterdir())[0]
    first.write_bytes(first.read_bytes() + b"\0")
    assert "differs from the data shipped model 'small-test'" in zoo.data_warning(weights, other, card["data"]["version"], folder)
    assert zoo.data_warning(weights, other, card["data"]["version"], folder) is None     # once per process
    assert zoo.data_warning(tmp_path / "not-shipped.pt", other, card["data"]["version"], folder) is None


def test_remeasured_card_keeps_the_training_fingerprint_and_warns_against_the_evaluation_one(carded, small_dataroot,
                                                                                              tmp_path):
    """A card measured again (benchmarks/ship_model.py --remeasure) on other data than it was trained on:
    weights untouched, data.fingerprint still the training data's, data.eval_fingerprint the data measured
    on, and the dataroot warning compares against the latter."""
    from rctad.shipping import remeasure_card
    folder = _copy(carded[0], tmp_path)
    path = folder / "small-test.json"
    card = json.loads(path.read_text())
    trained_on = {"scope": "all", "files": 1, "sha256": "ab" * 32}       # as if trained on other data
    card["data"]["fingerprint"] = card["data"]["eval_fingerprint"] = trained_on
    path.write_text(json.dumps(card))
    weights = folder / "small-test.pt"
    assert "differs from the data" in zoo.data_warning(weights, small_dataroot, card["data"]["version"], folder)
    zoo._FINGERPRINTS.clear()
    new = remeasure_card(folder, "small-test", note="measured again after a data change")
    assert new["data"]["fingerprint"] == trained_on and new["sha256"] == zoo.sha256_file(weights) == card["sha256"]
    assert new["data"]["eval_fingerprint"]["sha256"] == carded[1]["data"]["fingerprint"]["sha256"]
    assert new["metrics"]["clean"] == carded[1]["metrics"]["clean"]
    assert zoo.data_warning(weights, small_dataroot, card["data"]["version"], folder) is None
    md = (folder / "small-test.md").read_text()
    assert "| evaluation data fingerprint |" in md and "measured again after a data change" in md
    assert "3 probe frames match" in verify_shipped("small-test", folder)


def test_cli_refuses_unknown_and_damaged_models_with_one_line(carded, tmp_path):
    folder = _copy(carded[0], tmp_path)
    env = {**ENV, zoo.WEIGHTS_DIR_ENV: str(folder)}
    res = subprocess.run([sys.executable, "-m", "rctad", "eval", "--checkpoint", "nope", "--out", str(tmp_path / "e")],
                         env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "no shipped model named 'nope'" in res.stderr
    listing = subprocess.run([sys.executable, "-m", "rctad", "models"], env=env, capture_output=True, text=True, timeout=120)
    assert listing.returncode == 0 and listing.stdout.startswith("small-test  (small-test.pt")
    (folder / "small-test.pt").write_bytes(b"x")
    res = subprocess.run([sys.executable, "-m", "rctad", "models", "--verify", "small-test"], env=env,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "has sha256" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "e").exists()



def test_the_shipped_model_matches_its_card():
    """The package's own tiny-synth: in the listing, hash and code version verified, its three probe val
    frames replayed through the fp16 weights against the outputs its card recorded, within the size limit."""
    assert zoo.DEFAULT_SHIPPED in zoo.shipped_names()
    assert "3 probe frames match the card" in verify_shipped(zoo.DEFAULT_SHIPPED)
    card = zoo.read_card(zoo.DEFAULT_SHIPPED)
    assert (zoo.shipped_dir() / card.weights).stat().st_size <= 30 * 2**20
    assert card.data["fingerprint"]["scope"] == "all" and card.data["version"] == "v1.0-mini"
    clean = card.fields["metrics"]["clean"]
    assert all(clean[k] is not None for k in ("mAP", "NDS", "mIoU", "L2_avg", "cv_L2_avg"))


def test_grid_rows_of_a_demo_run_go_into_the_card(carded, tmp_path):
    """benchmarks/ship_model.py --grid-only: the demo's grid rows (RCA on and off per condition) join the
    card; weights, probe and clean metrics stay as carded."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import run_factory as rf
    from rctad.shipping import add_grid_rows

    folder = _copy(carded[0], tmp_path)
    before = json.loads((folder / "small-test.json").read_text())
    demo = tmp_path / "demo"
    rf.write_grid(demo / "grid_rca", "m", rca=True, severities=(2,))
    rf.write_grid(demo / "grid_routing_off", "m", rca=True, severities=(2,))
    card = add_grid_rows(folder, "small-test", demo)
    assert set(card["metrics"]["grid"]) == {f"{t}/{r}" for t in ("clean", "motion_blur-s2", "low_light-s2")
                                            for r in ("on", "routing off (tau 0)")}
    assert card["metrics"]["clean"] == before["metrics"]["clean"] and card["sha256"] == before["sha256"]
    md = (folder / "small-test.md").read_text()
    assert "## Under the demo's corruption grid" in md and "| motion_blur-s2 | routing off (tau 0) |" in md


def test_weights_trained_on_the_embedded_default_path_keep_the_embedded_default(small_checkpoint, tmp_path):
    """A checkpoint whose dataroot is the embedded default's own path ships with dataroot "" (it then
    evaluates from any folder, writing the set where it is absent); any other dataroot is kept."""
    from rctad.pipeline import DEFAULT_DATAROOT
    ckpt = torch.load(small_checkpoint, weights_only=True)
    ckpt["config"]["data"]["dataroot"] = str(DEFAULT_DATAROOT)
    torch.save(ckpt, tmp_path / "c.pt")
    assert torch.load(write_fp16_weights(tmp_path / "c.pt", tmp_path / "w.pt"), weights_only=True)["config"]["data"]["dataroot"] == ""
    original = torch.load(small_checkpoint, weights_only=True)["config"]["data"]["dataroot"]
    kept = torch.load(write_fp16_weights(small_checkpoint, tmp_path / "w2.pt"), weights_only=True)
    assert original and kept["config"]["data"]["dataroot"] == original


def test_a_calibration_adds_its_inference_keys_beside_those_on_the_card(tmp_path):
    """benchmarks/calibrate_seg.py after calibrate_nms.py (or the other way round): both keys stay."""
    from rctad.shipping import set_inference_keys
    path = tmp_path / "m.json"
    path.write_text(json.dumps({"name": "m", "inference": {"decode.det_nms_radii": [1.0]}}))
    set_inference_keys(path, {"decode.seg_thresholds": [0.4]}, "seg_threshold_calibration", {"split": "mini_train"})
    card = json.loads(path.read_text())
    assert card["inference"] == {"decode.det_nms_radii": [1.0], "decode.seg_thresholds": [0.4]}
    assert card["seg_threshold_calibration"] == {"split": "mini_train"} and card["name"] == "m"


def test_the_other_options_that_take_a_checkpoint_name_both_forms():
    """rctad drive --checkpoint (no default: one of --checkpoint / --expert / --baseline) and rctad demo --model."""
    import typer.main

    from rctad.cli.app import _register, app
    _register()
    commands = typer.main.get_command(app).commands
    for name, param in (("drive", "checkpoint"), ("demo", "model")):
        (option,) = [p for p in commands[name].params if p.name == param]
        assert "final.pt" in option.help and "shipped model's name" in option.help, name
    (model,) = [p for p in commands["demo"].params if p.name == "model"]
    assert zoo.DEFAULT_SHIPPED in model.help and "--quick" in model.help   # --quick evaluates the short run


def test_checkpoint_help_of_eval_ablate_and_bench_names_every_form_it_takes():
    import typer.main

    from rctad.cli.app import _register, app
    _register()
    commands = typer.main.get_command(app).commands
    for name in ("eval", "ablate", "bench"):
        (option,) = [p for p in commands[name].params if p.name == "checkpoint"]
        assert "final.pt" in option.help and "shipped model's name" in option.help, name
        assert str(zoo.DEFAULT_TRAIN_CHECKPOINT) in option.help and zoo.DEFAULT_SHIPPED in option.help, name


def test_a_replaced_model_is_refused_by_name_with_its_successor(carded, monkeypatch):
    monkeypatch.setitem(zoo.RETIRED, "old-model", ("tiny-synth-2", "trained on the reacting world"))
    with pytest.raises(UserError, match=r"'old-model' was replaced by 'tiny-synth-2' \(trained on the reacting world\)"):
        zoo.resolve_checkpoint("old-model", carded[0])


def test_the_first_shipped_model_is_refused_by_name_in_one_line(tmp_path):
    """`tiny-synth` left the package with issue 34: asking for it names its successor, exit 2, no traceback."""
    res = subprocess.run([sys.executable, "-m", "rctad", "eval", "--checkpoint", "tiny-synth", "--out", str(tmp_path / "e")],
                         capture_output=True, text=True, env=ENV, timeout=120)
    assert res.returncode == 2, res.stderr[-2000:]
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "'tiny-synth' was replaced by 'tiny-synth-2'" in lines[0], res.stderr
    assert "Traceback" not in res.stderr and not (tmp_path / "e").exists()
