"""What the demo's layout needs from `rctad report` (reports/tables.py, reports/figures.py): ablation
variants of a checkpoint with fitted alphas, a fault that only one grid ran, a metric that only the
clean run scored. Fake run directories from tests/run_factory.py."""
from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import run_factory as rf  # noqa: E402


def test_variants_of_a_checkpoint_with_fitted_alphas_fill_tables_vii_and_viii(tmp_path):
    """The shipped model's alphas are fitted (train.fit_alphas), not the paper's: its no-FILO / no-RCA /
    tau variants set no rca.alphas and still are Tables VII and VIII's rows."""
    from rctad.ablation import no_filo, no_rca, tau_sweep
    from rctad.config import build_config, to_toml
    from rctad.reports.runs import load_runs
    from rctad.reports.tables import rca_filo_table, tau_table
    path = rf.write_ablation(tmp_path / "ablate", [no_filo(), no_rca(), *tau_sweep([0.75, 0.85])])
    for v in ("no_filo", "no_rca", "tau_0.75", "tau_0.85"):
        cfg = build_config("tiny", toml_path=path / v / "config.toml", overrides={"rca.alphas": (0.45, 0.0, 0.05, 0.0, 0.5)})
        (path / v / "config.toml").write_text(to_toml(cfg))
        metrics = json.loads((path / v / "metrics.json").read_text())
        metrics["run"]["variant"]["alphas"] = list(cfg.rca.alphas)   # as the runner records them
        (path / v / "metrics.json").write_text(json.dumps(metrics))
    runs = load_runs([path]).variant_runs
    assert {(r["RCA"], r["FILO"]) for _, r in rca_filo_table(runs).iterrows()} == {("✓", "×"), ("×", "×"), ("✓", "✓")}
    assert [r["τ"] for _, r in tau_table(runs).iterrows()] == [0.75, 0.85]


def test_reliability_figures_draw_a_corruption_that_only_one_grid_ran(tmp_path):
    """The demo's routing-off grid runs two of the RCA grid's four faults: every fault still gets its R_t
    figure, drawn from the grids that ran it (a KeyError left out all of them)."""
    from rctad.reports.figures import reliability_figures
    from rctad.reports.runs import load_runs
    both = rf.write_grid(tmp_path / "on", "on", corruptions=("motion_blur", "low_light"), severities=(4,))
    one = rf.write_grid(tmp_path / "off", "off", corruptions=("motion_blur",), severities=(4,), seed=30)
    figures, notes = reliability_figures(load_runs([both, one]), tmp_path / "figs")
    assert len(figures) == 2 and not [n for n in notes if "failed" in n], notes
    assert all(png.stat().st_size > 1000 for _, png, _ in figures)


def test_severity_figures_skip_a_metric_only_the_clean_run_scored(tmp_path):
    """The demo scores pdm-open on the grid's clean run only: PDMS has no curve to draw, the other
    metrics' figures are drawn (a KeyError left out all of them)."""
    from rctad.reports.figures import severity_figures
    from rctad.reports.runs import load_runs
    grid = rf.write_grid(tmp_path / "g", "g", corruptions=("motion_blur",), severities=(4,))
    metrics = json.loads((grid / "clean" / "metrics.json").read_text())
    metrics.setdefault("protocols", {}).setdefault("planning", {})["pdm-open"] = {"NC": 0.9, "PDMS": 0.8}
    (grid / "clean" / "metrics.json").write_text(json.dumps(metrics))
    figures, notes = severity_figures(load_runs([grid]), tmp_path / "figs")
    assert sorted(png.name for _, png, _ in figures) == ["robustness_L2.png", "robustness_NDS.png",
                                                         "robustness_collision.png"]
    assert any("no corrupted grid run has PDMS" in n for n in notes), notes
