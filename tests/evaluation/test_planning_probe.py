"""`rctad eval --planning-probe` (rctad/evaluation/planning_probe.py): the clean frames planned again
blind and without ego status, the perception_dependence block, and its refusals."""
import dataclasses

import numpy as np
import pytest

from rctad.errors import UserError
from rctad.evaluation import planning_probe
from rctad.evaluation.request import check_probe_arg


def test_displacement_is_the_mean_and_max_waypoint_distance():
    clean = {"a": np.zeros((6, 2)), "b": np.zeros((6, 2)), "c": np.zeros((6, 2))}
    other = {"a": np.ones((6, 2)) * [3.0, 4.0], "b": np.zeros((6, 2))}   # "c" not planned: left out
    d = planning_probe.displacement(clean, other)
    assert d == {"mean_m": pytest.approx(2.5), "max_m": pytest.approx(5.0), "num_frames": 2}
    assert planning_probe.displacement(clean, other, tokens={"b"})["max_m"] == 0.0


def test_no_ego_status_zeroes_and_masks_only_the_past(small_dataroot):
    from rctad.data.build import load_records
    recs = load_records(small_dataroot, "v1.0-mini", "synth_val")
    out = planning_probe.without_ego_status(recs)
    assert all(not r.ego_history_mask.any() and not np.any(r.ego_history) for r in out)
    assert any(r.ego_history_mask.any() for r in recs)                     # the originals are untouched
    assert all(np.array_equal(a.ego_future, b.ego_future) and a.cam_paths == b.cam_paths for a, b in zip(recs, out))


def test_probe_is_refused_with_a_corruption():
    check_probe_arg(False, "fog", None)
    with pytest.raises(UserError, match="--planning-probe"):
        check_probe_arg(True, "fog", None)


def test_eval_with_the_probe_writes_perception_dependence(small_eval_base, tmp_path):
    from rctad.evaluation.runner import evaluate
    req = dataclasses.replace(small_eval_base, out=tmp_path / "probe", protocols=("vad", "pdm-open"),
                              planning_probe=True)
    m = evaluate(req)
    pdm = m["protocols"]["planning"]["pdm-open"]
    assert pdm["num_samples"] > 0 and set(pdm["per_frame"][0]) >= {"NC", "DAC", "TTC", "EP", "C", "PDMS"}
    assert pdm["gt_plan"]["NC"] == 1.0 and pdm["gt_plan"]["DAC"] == 1.0
    block = m["perception_dependence"]
    assert set(block) >= {"clean", "blind_cameras", "no_ego_status"}
    for name in ("blind_cameras", "no_ego_status"):
        b = block[name]
        assert b["displacement"]["num_frames"] == 8 and b["displacement"]["max_m"] >= b["displacement"]["mean_m"] >= 0
        assert set(b) >= {"L2_avg", "NC", "DAC", "PDMS", "change"}
        # the written scores are rounded to 6 decimals, their difference computed before rounding
        assert b["change"]["PDMS"] == pytest.approx(b["PDMS"] - block["clean"]["PDMS"], abs=2e-6)
    # the protocol scores the plans as written to planning.jsonl (rounded), the probe the plans in memory
    assert block["clean"]["PDMS"] == pytest.approx(pdm["PDMS"], abs=1e-5)
