"""The report's pdm-open, curb and perception-probe cells (reports/table_planning.py, reports/robustness.py):
values from metrics.json shown in percent / metres, columns only where a run has them."""
import json

import pytest

import run_factory as rf
from rctad.reports.robustness import shown_metrics
from rctad.reports.runs import load_runs
from rctad.reports.table_planning import CURB_COLUMNS, MOVED, PDM_COLUMNS, planning_table

PDM = {"protocol": "pdm-open (test)", "NC": 0.9, "DAC": 0.8, "TTC": 0.7, "EP": 0.6, "C": 1.0, "PDMS": 0.55,
       "baseline_cv": {"NC": 0.5, "DAC": 0.5, "TTC": 0.5, "EP": 0.5, "C": 0.5, "PDMS": 0.25},
       "gt_plan": {"NC": 1.0, "DAC": 1.0, "TTC": 1.0, "EP": 1.0, "C": 1.0, "PDMS": 1.0}}
PROBE = {"clean": {"L2_avg": 1.0, "NC": 0.9, "DAC": 0.8, "PDMS": 0.55},
         "blind_cameras": {"L2_avg": 1.1, "NC": 0.9, "DAC": 0.8, "PDMS": 0.5, "displacement": {"mean_m": 0.25}},
         "no_ego_status": {"L2_avg": 7.0, "NC": 0.4, "DAC": 0.3, "PDMS": 0.1, "displacement": {"mean_m": 9.5}}}


def _run(tmp_path, with_pdm: bool):
    path = rf.write_run(tmp_path / ("pdm" if with_pdm else "plain"), "pdm" if with_pdm else "plain", seed=3)
    if with_pdm:
        m = json.loads((path / "metrics.json").read_text())
        m.setdefault("protocols", {}).setdefault("planning", {})["pdm-open"] = PDM
        m["protocols"]["planning"]["bev-planner-curb"] = {"protocol": "curb (test)",
                                                           "curb_collision": {"1s": 0.0, "2s": 1.5, "3s": 4.5}}
        m["perception_dependence"] = PROBE
        (path / "metrics.json").write_text(json.dumps(m))
    return path


def test_planning_table_shows_pdm_curb_and_probe_cells(tmp_path):
    table = planning_table(load_runs([_run(tmp_path, True)]).runs)
    row = table[table["Protocol"] == "pdm-open (test)"]
    pdm_row = row[~row["Method"].str.contains(":")].iloc[0]
    assert [pdm_row[c] for c in PDM_COLUMNS] == pytest.approx([90.0, 80.0, 70.0, 60.0, 100.0, 55.0])
    assert table[table["Method"].str.endswith("human (GT plan)")].iloc[0]["PDMS"] == pytest.approx(100.0)
    cv = table[table["Method"].str.endswith("constant-velocity baseline") & (table["Protocol"] == "pdm-open (test)")]
    assert cv.iloc[0]["PDMS"] == pytest.approx(25.0)
    curb = table[table["Protocol"] == "curb (test)"].iloc[0]
    assert [curb[c] for c in CURB_COLUMNS] == [0.0, 1.5, 4.5]
    blind = table[table["Method"].str.endswith("blind cameras")].iloc[0]
    assert blind["L2 Avg"] == 1.1 and blind[MOVED] == 0.25 and blind["PDMS"] == pytest.approx(50.0)
    assert table[table["Method"].str.endswith("no ego status")].iloc[0][MOVED] == 9.5


def test_columns_appear_only_where_a_run_has_them(tmp_path):
    table = planning_table(load_runs([_run(tmp_path, False)]).runs)
    assert not set(PDM_COLUMNS + CURB_COLUMNS + [MOVED]) & set(table.columns)
    grid = load_runs([rf.write_grid(tmp_path / "g", "g", robustness=True)]).grids
    assert shown_metrics(grid) == ["NDS", "L2", "collision"]


def test_the_subset_table_shows_the_hard_frames_and_the_probe_on_them(tmp_path):
    """reports/table_subset.py: a run scored with --subset hard (and the probe) gets one row of its own;
    a run without a subset block gives no table."""
    from rctad.reports.table_subset import subset_planning_table
    path = _run(tmp_path, True)
    m = json.loads((path / "metrics.json").read_text())
    m["subset"] = {"name": "hard", "frames": 6, "of": 80,
                   "planning": {"L2": {"1s": 0.3, "2s": 1.0, "3s": 2.0, "avg": 1.1}, "collision": {"avg": 0.0},
                                "baseline_cv": {"L2": {"avg": 1.2}}},
                   "pdm-open": {"NC": 1.0, "PDMS": 0.93}}
    m["perception_dependence"]["subset"] = {"name": "hard", **PROBE}
    (path / "metrics.json").write_text(json.dumps(m))
    table = subset_planning_table(load_runs([path]).runs)
    row = table.iloc[0]
    assert row["Subset"] == "hard (6 of 80 frames)" and row["L2 Avg"] == 1.1 and row["CV L2 Avg"] == 1.2
    assert row["PDMS"] == pytest.approx(93.0) and row["Blind L2 Avg"] == 1.1 and row["Blind moved (m)"] == 0.25
    assert row["No ego status L2 Avg"] == 7.0
    assert subset_planning_table(load_runs([_run(tmp_path, False)]).runs) is None
