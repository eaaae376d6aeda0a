"""`rctad demo --quick` end to end on a small synthetic set: train, grids with RCA on and off,
ablations, bench, and a report whose tables and figures exist."""
import json
import os
import subprocess
import sys

from conftest import small_overrides


def test_demo_quick_runs_end_to_end(small_dataroot, tmp_path):
    sets = []
    for s in small_overrides(small_dataroot):
        if s.startswith("data.dataroot="):
            continue
        sets += ["--set", s]
    out = tmp_path / "demo"
    res = subprocess.run([sys.executable, "-m", "rctad", "demo", "--quick", "--dataroot", str(small_dataroot), *sets,
                          "--out", str(out)], env={**os.environ, "OMP_NUM_THREADS": "1"},
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    report = out / "report.md"
    assert f"report: {report}" in res.stdout
    text = report.read_text()
    for title in ("Table I", "Table II", "Table III", "Table IV", "Table V", "Table VI", "Table VII",
                  "Table VIII", "Table IX", "Table X"):
        assert title in text, title
    assert "reported in the paper" in text
    for d in ("train/final.pt", "grid_rca/grid.json", "grid_rca/robustness.json", "grid_routing_off/robustness.json",
              "ablate/ablation.json", "bench/metrics.json", "ego_mlp/metrics.json"):
        assert (out / d).is_file(), d
    assert "routing off (τ = 0)" in text                                  # the second grid: tau 0
    assert sorted(p.name for p in (out / "grid_routing_off").iterdir() if p.is_dir()) == ["motion_blur-s4"]
    clean = json.loads((out / "grid_rca" / "clean" / "metrics.json").read_text())
    assert {"blind_cameras", "no_ego_status"} <= set(clean["perception_dependence"])   # the probe rides on clean
    assert "blind cameras" in text
    figures = list((out / "report_figures").glob("*.png"))
    assert figures and all(f.stat().st_size > 1000 for f in figures)
