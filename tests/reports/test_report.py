"""`rctad report`: tables I-X and robustness from fake run directories (tests/run_factory.py)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib.image as mpimg
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import run_factory as rf  # noqa: E402

from rctad import ablation  # noqa: E402
from rctad.errors import UserError  # noqa: E402
from rctad.reports.markdown import write_report  # noqa: E402
from rctad.reports.paper import paper_data  # noqa: E402

PAPER = "reported in the paper"
TITLES = {
    "Table I: open-loop planning": ["Method", "Backbone", "Protocol", "L2 1s", "L2 2s", "L2 3s", "L2 Avg",
                                    "Collision 1s", "Collision 2s", "Collision 3s", "Collision Avg", "Ego status used"],
    "Table II: motion prediction": ["Method", "Backbone", "ADE Car", "ADE Ped", "FDE Car", "FDE Ped", "EPA Car",
                                    "EPA Ped", "MR Car", "MR Ped"],
    "Table III: 3D detection": ["Method", "Backbone", "mAP", "NDS", "Car", "Truck", "Bus", "Trailer", "C. vehicle",
                                "Ped", "Motorcycle", "Bicycle", "Barrier", "T. Cone"],
    "Table IV: BEV segmentation": ["Method", "Backbone", "Input Size", "mIoU", "Drivable", "Ped. crossing", "Walkway",
                                   "Divider", "Vehicle", "Pedestrian"],
    "Table V: multi-object tracking": ["Method", "Backbone", "AMOTA", "AMOTP", "Recall", "IDS"],
    "Table VI: component-wise ablation": ["Method", "Backbone", "RCA", "Planner", "Det&Seg Head", "mAP", "NDS", "IoU",
                                          "ADE", "FDE", "EPA"],
    "Table VII: RCA and FILO": ["Method", "Backbone", "RCA", "FILO", "NDS"],
    "Table VIII: reliability threshold": ["Method", "Backbone", "τ", "mAP", "NDS"],
    "Table IX: sensitivity of α1 and α2": ["Method", "Backbone", "Variant", "α1 (IoU)", "α2 (Conf)", "α3 (1−H)",
                                           "α4 (S)", "α5 (P)", "NDS"],
    "Table X: runtime and memory": ["Method", "Backbone", "Memory (GB)", "Latency (ms)", "GFLOPs", "Params (M)", "FPS",
                                    "Device", "Precision"],
    "Robustness: corruption x severity": ["Corruption", "Severity", "NDS (RCA)", "NDS (no RCA)", "L2 Avg (RCA)",
                                          "L2 Avg (no RCA)", "Collision Avg (RCA)", "Collision Avg (no RCA)"],
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("runs")
    root = rf.write_dataroot(base / "data")
    variants = [ablation.no_filo(), ablation.no_rca(), *ablation.tau_sweep([0.65, 0.75, 0.85]),
                *ablation.alpha_sweep(), *ablation.component_variants()]
    return {
        "root": root,
        "main": rf.write_run(base / "main", "main", 1, dataroot=root),
        "partial": rf.write_run(base / "partial", "partial", 2, dataroot=root, predictions=False,
                                drop=("planning.L2.3s", "tracking", "detection.per_class_AP.bus")),
        "grid_rca": rf.write_grid(base / "grid_rca", "RCT-AD", rca=True, dataroot=root),
        "grid_no_rca": rf.write_grid(base / "grid_no_rca", "RCT-AD (no RCA)", rca=False, dataroot=root,
                                     skip=("low_light-s5",)),
        "ablate": rf.write_ablation(base / "ablate", variants, dataroot=root),
        "bench": rf.write_bench(base / "bench"),
    }


@pytest.fixture(scope="module")
def report(runs, tmp_path_factory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("out") / "report.md"
    order = ("main", "partial", "grid_rca", "grid_no_rca", "ablate", "bench")
    path = write_report([runs[k] for k in order], out)
    return path, path.read_text()


def section(md: str, title: str) -> str:
    start = md.index(f"### {title}\n")
    end = md.find("\n### ", start + 1)
    return md[start:] if end < 0 else md[start:end]


def header(block: str) -> list[str]:
    line = next(line for line in block.splitlines() if line.startswith("| "))
    return [c.strip() for c in line.strip("|").split("|")]


def rows(block: str, first: str | None = None) -> list[list[str]]:
    """Body rows of the first table in `block` (or of the first table after the line starting with `first`)."""
    lines = block.splitlines()
    if first is not None:
        lines = lines[next(i for i, line in enumerate(lines) if line.startswith(first)):]
    start = next(i for i, line in enumerate(lines) if line.startswith("| ")) + 2
    out = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        out.append([c.strip() for c in line.strip("|").split("|")])
    return out


def measured(block: str) -> list[list[str]]:
    return rows(block.split("**Reported in the paper**")[0])


def row_of(table: list[list[str]], method: str, protocol: str | None = None) -> list[str]:
    return next(r for r in table if r[0] == method and (protocol is None or r[2] == protocol))


def test_every_table_has_the_paper_columns_and_horizons(report):
    _, md = report
    for title, columns in TITLES.items():
        assert header(section(md, title)) == columns, title
    assert "### Robustness summary: grid 'grid_rca' (RCA)" in md
    assert header(section(md, "Robustness summary: grid 'grid_rca' (RCA)")) == [
        "Corruption", "RR NDS", "RR L2", "RR collision", "CE NDS", "CE L2", "CE collision", "AUROC (1 − R_t)"]


def test_every_table_names_its_protocol_and_data(report):
    _, md = report
    for title in TITLES:
        block = section(md, title)
        assert "Protocol:" in block and "Data:" in block, title
    table1 = section(md, "Table I: open-loop planning")
    assert "Protocol: planning: VAD/ST-P3 (averaged)" in table1
    assert "v1.0-mini / split mini_val" in table1


def test_measured_values_come_from_metrics_json(report, runs):
    _, md = report
    m = json.loads((runs["main"] / "metrics.json").read_text())
    det = row_of(measured(section(md, "Table III: 3D detection")), "main")
    assert det[2:4] == [f"{100 * m['detection']['mAP']:.1f}", f"{100 * m['detection']['NDS']:.1f}"]
    assert det[4] == f"{100 * m['detection']['per_class_AP']['car']:.1f}"
    assert det[8] == f"{100 * m['detection']['per_class_AP']['construction_vehicle']:.1f}"   # C. vehicle column
    plan = measured(section(md, "Table I: open-loop planning"))
    averaged, at_t = row_of(plan, "main", "VAD/ST-P3 (averaged)"), row_of(plan, "main", "UniAD (at t)")
    assert averaged[3:7] == [f"{m['planning']['L2'][h]:.2f}" for h in ("1s", "2s", "3s", "avg")]
    assert at_t[3:7] == [f"{m['planning']['uniad']['L2'][h]:.2f}" for h in ("1s", "2s", "3s", "avg")]
    assert averaged[3:7] != at_t[3:7]
    assert row_of(plan, "main: constant-velocity baseline")[3] == f"{m['planning']['baseline_cv']['L2']['1s']:.2f}"


def test_segmentation_by_range_follows_table_iv_with_values_from_metrics_json(report, runs):
    _, md = report
    m = json.loads((runs["main"] / "metrics.json").read_text())["segmentation"]["by_range"]["bands"]
    assert md.index("### Table IV by range (not in the paper)") > md.index("### Table IV: BEV segmentation")
    block = section(md, "Table IV by range (not in the paper)")
    assert header(block) == ["Method", "Backbone", "Range"] + TITLES["Table IV: BEV segmentation"][3:]
    main = [r for r in rows(block) if r[0] == "main"]
    assert [r[2] for r in main] == list(m)
    far = main[2]
    assert far[3] == f"{100 * m['30-51.2 m']['mIoU']:.1f}" and far[4] == f"{100 * m['30-51.2 m']['IoU']['drivable_area']:.1f}"


def test_range_table_notes_runs_without_the_breakdown(tmp_path):
    from rctad.reports.runs import read_run
    from rctad.reports.tables import segmentation_range_table
    old = rf.write_run(tmp_path / "old", "old", seed=3, drop=("segmentation.by_range",), predictions=False)
    new = rf.write_run(tmp_path / "new", "new", seed=4, predictions=False)
    runs = [read_run(p, []) for p in (old, new)]
    df = segmentation_range_table(runs)
    assert set(df["Method"]) == {"new"} and list(df["Range"]) == ["0-15 m", "15-30 m", "30-51.2 m"]
    assert any("left out" in n and "old" in n for n in df.attrs["notes"])
    assert segmentation_range_table(runs[:1]) is None


def test_paper_rows_are_labelled_and_kept_apart(report):
    _, md = report
    for title in list(TITLES)[:10]:
        block = section(md, title)
        assert all(PAPER not in " ".join(r) for r in measured(block)), title
        paper_rows = rows(block, "**Reported in the paper**")
        assert paper_rows and all(r[0] == PAPER for r in paper_rows), title
    paper = rows(section(md, "Table III: 3D detection"), "**Reported in the paper**")
    assert row_of([r[1:] for r in paper], "RCT-AD-L (Ours)")[2:4] == ["52.9", "61.5"]


def test_paper_json_rows_match_their_columns():
    tables = paper_data()["tables"]
    assert list(tables) == ["I", "II", "III", "IV", "V", "VI", "VII", "VIII", "IX", "X"]
    for tid, table in tables.items():
        for row in table["rows"]:
            assert set(row["values"]) == set(table["columns"]), (tid, row["method"])
            assert row["method"]
    assert tables["I"]["rows"][-1]["values"]["L2 Avg"] == 0.54 and tables["X"]["rows"][-1]["values"]["FPS"] == 7.2


def test_no_paper_flag_leaves_the_paper_out(runs, tmp_path):
    md = write_report([runs["main"]], tmp_path / "r.md", include_paper=False).read_text()
    assert PAPER not in md and "### Table III: 3D detection" in md


def test_missing_metric_gives_dash_and_note(report):
    """A metric a run lacks is '-' with a note (a path that is no run at all is refused:
    tests/evaluation/test_hardening.py::test_report_refuses_what_is_not_a_run)."""
    _, md = report
    det = measured(section(md, "Table III: 3D detection"))
    assert row_of(det, "partial")[6] == "-"                          # Bus AP dropped
    assert "run 'partial' has no detection.per_class_AP.bus in metrics.json" in section(md, "Table III: 3D detection")
    assert row_of(measured(section(md, "Table I: open-loop planning")), "partial", "VAD/ST-P3 (averaged)")[5] == "-"
    tracking = section(md, "Table V: multi-object tracking")
    assert "left out (no tracking metrics): partial" in tracking and "bench" not in tracking  # bench: by design
    sev = measured(section(md, "Robustness: corruption x severity"))
    low5 = next(r for r in sev if r[:2] == ["low_light", "5"])
    assert low5[2] != "-" and low5[3] == "-"
    assert "condition 'low_light-s5' has no run" in md


def test_ablation_tables_select_their_variants(report):
    _, md = report
    six = measured(section(md, "Table VI: component-wise ablation"))
    assert [r[0] for r in six] == ["ablate/full", "ablate/rca_head", "ablate/rca_only", "ablate/rca_planner"]
    assert row_of(six, "ablate/rca_only")[2:5] == ["✓", "×", "×"] and row_of(six, "ablate/rca_only")[5:8] == ["-"] * 3
    assert "inference-time removal (not retrained)" in section(md, "Table VI: component-wise ablation")
    seven = measured(section(md, "Table VII: RCA and FILO"))
    # the no-RCA run is RCA x, FILO x (FILO lives inside RCA); the paper's RCA x / FILO check row has no run
    assert {(r[2], r[3]) for r in seven} == {("✓", "×"), ("×", "×"), ("✓", "✓")}
    assert "so RCA off removes FILO too" in section(md, "Table VII: RCA and FILO")
    assert [r[2] for r in measured(section(md, "Table VIII: reliability threshold"))] == ["0.65", "0.75", "0.85"]
    nine = measured(section(md, "Table IX: sensitivity of α1 and α2"))
    assert [r[2] for r in nine] == ["-α1", "+α1", "-α2", "+α2", "Selected (default)"]
    for r in nine:
        assert abs(sum(float(x) for x in r[3:8]) - 1.0) < 0.03     # two-decimal display of weights summing to 1


def test_robustness_summary_reads_robustness_json(report, runs):
    _, md = report
    rob = json.loads((runs["grid_rca"] / "robustness.json").read_text())
    table = measured(section(md, "Robustness summary: grid 'grid_rca' (RCA)"))
    blur = next(r for r in table if r[0] == "motion_blur")
    assert blur[1] == f"{rob['metrics']['NDS']['per_corruption']['motion_blur']['RR']:.3f}"
    assert blur[2] == f"{rob['metrics']['L2']['per_corruption']['motion_blur']['RR']:.3f}"
    assert blur[7] == f"{rob['auroc']['motion_blur']:.3f}"
    mean = next(r for r in table if r[0].startswith("mean"))
    assert mean[1] == f"{rob['metrics']['NDS']['mRR']:.3f}"


def test_rr_and_auroc_are_computed_without_robustness_json(tmp_path, runs):
    with_json = rf.write_grid(tmp_path / "a", "A", robustness=True)
    without = rf.write_grid(tmp_path / "b", "B", robustness=False)
    md_a = write_report([with_json], tmp_path / "a.md", include_paper=False).read_text()
    md_b = write_report([without], tmp_path / "b.md", include_paper=False).read_text()
    ta = measured(section(md_a, "Robustness summary: grid 'a' (RCA)"))
    tb = measured(section(md_b, "Robustness summary: grid 'b' (RCA)"))
    assert [r[1:4] for r in ta] == [r[1:4] for r in tb]              # RR: same numbers either way
    assert all(r[7] != "-" for r in tb)
    assert "computed by the report" in section(md_b, "Robustness summary: grid 'b' (RCA)")


def test_figures_exist_as_non_empty_pngs_with_relative_links(report):
    path, md = report
    links = [line.split("](")[1].rstrip(")") for line in md.splitlines() if line.startswith("![")]
    names = {Path(link).name.split("_")[0] for link in links}
    assert {"robustness", "reliability", "bev", "cameras"} <= names
    for link in links:
        assert not Path(link).is_absolute() and link.startswith("report_figures/")
        png = path.parent / link
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
        img = mpimg.imread(png)
        assert img.shape[0] > 100 and img.shape[1] > 100 and img.std() > 0.01   # not a blank canvas
    assert not [p for p in path.parent.rglob(".*") if p.is_file()]             # no temp files left


def test_figures_without_dataroot_or_predictions_are_skipped_with_a_note(tmp_path):
    run = rf.write_run(tmp_path / "r", "r", 3, dataroot=tmp_path / "absent", predictions=True)
    md = write_report([run], tmp_path / "rep.md").read_text()
    assert "six-camera figure skipped" in md
    assert "boxes (global frame) and GT are not drawn" in md
    assert "### BEV view: r" in md
    bare = rf.write_run(tmp_path / "bare", "bare", 4, predictions=False)
    md = write_report([bare], tmp_path / "bare.md").read_text()
    assert "no BEV figure" in md and "### Table I: open-loop planning" in md


def test_a_report_without_a_grid_says_so(runs, tmp_path):
    md = write_report([runs["main"]], tmp_path / "rep.md").read_text()
    assert "No corruption grid given" in md


def test_bad_arguments_are_user_errors(tmp_path, runs):
    with pytest.raises(UserError, match=r"\.md"):
        write_report([runs["main"]], tmp_path / "report.txt")
    with pytest.raises(UserError, match="no run directories"):
        write_report([], tmp_path / "report.md")


def test_cli_report_command(tmp_path, runs):
    import typer
    from typer.testing import CliRunner

    from rctad.cli.report import register

    app = typer.Typer()
    register(app)
    app.command("noop")(lambda: None)  # keep `report` a named sub-command
    out = tmp_path / "cli.md"
    result = CliRunner().invoke(app, ["report", str(runs["main"]), "--out", str(out), "--no-paper"])
    assert result.exit_code == 0, result.output
    assert result.output.strip() == str(out) and PAPER not in out.read_text()


def test_constant_velocity_row_has_its_own_collision_or_dashes(report, runs, tmp_path):
    _, md = report
    m = json.loads((runs["main"] / "metrics.json").read_text())
    cv = row_of(measured(section(md, "Table I: open-loop planning")), "main: constant-velocity baseline")
    assert cv[1] == "-"                                                     # no network, no backbone
    assert cv[3:7] == [f"{m['planning']['baseline_cv']['L2'][h]:.2f}" for h in ("1s", "2s", "3s", "avg")]
    assert cv[7:11] == [f"{m['planning']['baseline_cv']['collision'][h]:.2f}" for h in ("1s", "2s", "3s", "avg")]
    assert cv[7:11] != cv[3:7]
    l2_only = rf.write_run(tmp_path / "l2only", "l2only", 5, predictions=False,
                           drop=("planning.baseline_cv.collision",))
    block = section(write_report([l2_only], tmp_path / "r.md", include_paper=False).read_text(),
                    "Table I: open-loop planning")
    row = row_of(measured(block), "l2only: constant-velocity baseline")
    assert row[3] != "-" and row[7:11] == ["-"] * 4
    assert "gives its L2 only, so its collision columns show '-' (runs: l2only)" in block


def test_planner_inputs_sentence_shown_once_verbatim(report, tmp_path):
    _, md = report
    block = section(md, "Table I: open-loop planning")
    assert block.count(rf.PLANNER_INPUTS) == 1 and f"Planner inputs: {rf.PLANNER_INPUTS}" in block
    assert "ego status is not a planner input" not in block and md.count(rf.PLANNER_INPUTS) == 1
    assert "planning: 10 sample(s) scored; 2 skipped" in block
    old = rf.write_run(tmp_path / "old", "old", 6, predictions=False, drop=("planning.planner_inputs",))
    block = section(write_report([old], tmp_path / "r.md").read_text(), "Table I: open-loop planning")
    assert "Planner inputs: ego status is not a planner input" in block


def test_grid_without_rca_has_no_auroc_and_says_why(report):
    _, md = report
    block = section(md, "Robustness summary: grid 'grid_no_rca' (no RCA)")
    assert all(r[7] == "-" for r in measured(block))
    assert "RCA is off in this grid, so no R_t is scored" in block and "AUROC computed" not in block
    figs = md.split("## Figures")[1]
    assert "no R_t in no RCA, s5 (RCA off" in figs and "R_t (no RCA" not in figs
    assert "corruption schedule: frames bursts:2:4, cameras all (grids: RCA, no RCA)" in md


def test_undefined_resilience_rate_is_explained(tmp_path):
    grid = rf.write_grid(tmp_path / "g", "G", corruptions=("motion_blur",), severities=(1,), robustness=False)
    clean = json.loads((grid / "clean" / "metrics.json").read_text())
    clean["detection"]["NDS"] = 0.0
    (grid / "clean" / "metrics.json").write_text(json.dumps(clean))
    block = section(write_report([grid], tmp_path / "r.md").read_text(), "Robustness summary: grid 'g' (RCA)")
    assert row_of(measured(block), "motion_blur")[1] == "-"
    assert "RR NDS '-' for motion_blur: the clean NDS is 0 and RR divides by it" in block
    assert "`--set rca.enabled=false`" in write_report([grid], tmp_path / "r2.md").read_text()


def test_corrupted_runs_say_so_in_the_data_line_and_bench_is_a_bench(tmp_path, runs):
    corr = {"type": "motion_blur", "severity": 3, "frames": "bursts:2:4", "cameras": "all", "seed": 0}
    run = rf.write_run(tmp_path / "c", "c", 7, corruption=corr, predictions=False)
    md = write_report([run, runs["bench"]], tmp_path / "r.md", include_paper=False).read_text()
    assert "corrupted: motion_blur s3 (frames bursts:2:4, cameras all) (runs: c [motion_blur s3])" in \
        section(md, "Table III: 3D detection")
    bench = row_of(rows(md.split("## Summary")[1]), "bench")
    assert bench[1] == "bench" and bench[9] == "-"
    table_x = section(md, "Table X: runtime and memory")
    assert "Protocol: runtime: batch size 1, 3 warm-up + 10 timed frames" in table_x
    assert row_of(rows(table_x), "bench")[-1] == "bf16", "Table X names the precision measured"
    assert "left out" not in table_x and "left out" not in section(md, "Table I: open-loop planning")


def test_severity_axes_start_at_zero_and_traces_follow_timestamps():
    import pandas as pd

    from rctad.reports.figures import _axis_top, _scene_frames

    class FakeRun:
        def __init__(self, nds):
            self.missing, self.metrics = False, {"detection": {"NDS": nds}, "planning": {"collision": {"avg": 0.0}}}

    grids = [{("clean", 0): FakeRun(0.5), ("fog", 1): FakeRun(0.2)}]
    assert _axis_top("NDS", grids) == pytest.approx(55.0) and _axis_top("collision", grids) == 1.0
    assert _axis_top("NDS", [{("clean", 0): FakeRun(0.99)}]) == 100.0
    df = pd.DataFrame({"scene": ["s", "s", "s"], "frame": [2, 0, 1], "timestamp": [30, 10, 20]})
    assert list(_scene_frames(df, "s")["frame"]) == [0, 1, 2]


def test_routing_table_reads_the_reliability_block(report, runs):
    _, md = report
    block = section(md, "RCA routing per condition")
    table = measured(block)
    m = json.loads((runs["grid_rca"] / "motion_blur-s3" / "metrics.json").read_text())
    row = next(r for r in table if r[:3] == ["RCA", "motion_blur", "3"])
    assert row[3] == f"{m['reliability']['mean_R']:.3f}" and row[5:9] == ["0", "8", "4", "0"]
    assert row[9] == f"{m['reliability']['auroc']:.3f}"
    assert all(r[0] == "RCA" for r in table)                     # the no-RCA grid is left out, with a note
    assert "grid 'no RCA' left out: RCA off" in block
