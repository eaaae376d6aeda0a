"""The paper's Tables I-X, one function per table, each a DataFrame with one row per measured run.

Columns and horizons follow the paper's layout. Units follow the paper too: mAP, NDS, per-class AP
and IoU are shown in % (metrics.json holds the devkit's fractions, multiplied by 100 here); L2 in m,
collision rate in % (as metrics.json holds them); ADE/FDE in m; EPA, MR, AMOTA, recall as fractions.
A missing run or metric leaves None (printed "-") and a note in `df.attrs["notes"]`.
"""
from __future__ import annotations

import pandas as pd

from rctad.config import DETECTION_CLASSES, SEG_CLASSES
from rctad.evaluation import tasks
from rctad.evaluation.results import dig
from rctad.reports.cells import Missing, finish, grouped, head, tick
from rctad.reports.runs import DEFAULT_RCA, Run
from rctad.reports.table_planning import planning_table, with_sections
from rctad.reports.table_subset import subset_planning_table

PAPER_DET_ORDER = ("car", "truck", "bus", "trailer", "construction_vehicle", "pedestrian",
                   "motorcycle", "bicycle", "barrier", "traffic_cone")
DET_LABELS = {"car": "Car", "truck": "Truck", "bus": "Bus", "trailer": "Trailer",
              "construction_vehicle": "C. vehicle", "pedestrian": "Ped", "motorcycle": "Motorcycle",
              "bicycle": "Bicycle", "barrier": "Barrier", "traffic_cone": "T. Cone"}
SEG_LABELS = {"drivable_area": "Drivable", "ped_crossing": "Ped. crossing", "walkway": "Walkway",
              "divider": "Divider", "vehicle": "Vehicle", "pedestrian": "Pedestrian"}
ALPHA_COLUMNS = ("α1 (IoU)", "α2 (Conf)", "α3 (1−H)", "α4 (S)", "α5 (P)")
assert set(PAPER_DET_ORDER) == set(DETECTION_CLASSES) and set(SEG_LABELS) == set(SEG_CLASSES)


def _fmt(columns, spec: str) -> dict[str, str]:
    return {c: spec for c in columns}


def motion_table(runs: list[Run]) -> pd.DataFrame:
    """Table II: minADE, minFDE (m), EPA, MR for car and pedestrian."""
    spec = [("ADE", "minADE"), ("FDE", "minFDE"), ("EPA", "EPA"), ("MR", "MR")]
    cols = [f"{m} {c}" for m, _ in spec for c in ("Car", "Ped")]
    miss, rows = Missing(), []
    notes: list[str] = []
    runs = with_sections(runs, notes, "motion")
    for run in runs:
        row = head(run)
        for m, key in spec:
            row[f"{m} Car"] = miss.value(run, "motion", "car", key)
            row[f"{m} Ped"] = miss.value(run, "motion", "pedestrian", key)
        rows.append(row)
    return finish(rows, ["Method", "Backbone"] + cols, title="Table II: motion prediction",
                  caption="ADE (m) ↓, FDE (m) ↓, EPA ↑, MR ↓ (fractions, as the paper prints them); "
                          "6 modes x 12 steps (6 s).",
                  formats=_fmt(cols, ".2f"), runs=runs, sections=("motion",), notes=notes + miss.notes())


def detection_table(runs: list[Run]) -> pd.DataFrame:
    """Table III: mAP, NDS and per-class AP (%), classes in the paper's column order."""
    cls_cols = [DET_LABELS[c] for c in PAPER_DET_ORDER]
    miss, rows = Missing(), []
    notes: list[str] = []
    runs = with_sections(runs, notes, "detection")
    for run in runs:
        row = {**head(run), "mAP": miss.value(run, "detection", "mAP", scale=100),
               "NDS": miss.value(run, "detection", "NDS", scale=100)}
        row.update({DET_LABELS[c]: miss.value(run, "detection", "per_class_AP", c, scale=100)
                    for c in PAPER_DET_ORDER})
        rows.append(row)
    cols = ["mAP", "NDS"] + cls_cols
    return finish(rows, ["Method", "Backbone"] + cols, title="Table III: 3D detection",
                  caption="mAP ↑, NDS ↑ and per-class AP ↑, in %.",
                  formats=_fmt(cols, ".1f"), runs=runs, sections=("detection",), notes=notes + miss.notes())


def segmentation_table(runs: list[Run]) -> pd.DataFrame:
    """Table IV: backbone, input size, mIoU (%) and the IoU (%) of every BEV class."""
    cls_cols = [SEG_LABELS[c] for c in SEG_CLASSES]
    miss, rows, notes, grids = Missing(), [], [], {}
    runs = with_sections(runs, notes, "segmentation")
    for run in runs:
        row = {**head(run), "Input Size": run.input_size,
               "mIoU": miss.value(run, "segmentation", "mIoU", scale=100)}
        row.update({SEG_LABELS[c]: miss.value(run, "segmentation", "IoU", c, scale=100) for c in SEG_CLASSES})
        rows.append(row)
        if dig(run.metrics, "segmentation", "grid"):
            grids.setdefault(f"BEV grid {_grid_text(run.metrics['segmentation']['grid'])}", []).append(run.label)
    cols = ["mIoU"] + cls_cols
    return finish(rows, ["Method", "Backbone", "Input Size"] + cols, title="Table IV: BEV segmentation",
                  caption="mIoU ↑ and per-class IoU ↑, in %.",
                  formats=_fmt(cols, ".1f"), runs=runs, sections=("segmentation",),
                  notes=notes + grouped(grids))


def _percent(v) -> float | None:
    """A fraction as %, None where it is undefined (no GT and no prediction in the band)."""
    return None if v is None else 100 * float(v)


def segmentation_range_table(runs: list[Run]) -> pd.DataFrame | None:
    """Beside Table IV (not in the paper): mIoU (%) and the IoU (%) of each class per range band
    (rctad.evaluation.segmentation, square rings of max(|x|, |y|)); each run shows its own bands.
    None when no run has the breakdown."""
    with_bands = [r for r in runs if dig(r.metrics, "segmentation", "by_range", "bands")]
    if not with_bands:
        return None
    left = [r.label for r in runs if r not in with_bands and not r.missing and dig(r.metrics, "segmentation")]
    notes = [f"left out (metrics.json without a range breakdown; `rctad score` rewrites it): {', '.join(left)}"] if left else []
    rows, grids = [], {}
    for run in with_bands:
        seg = run.metrics["segmentation"]
        for band, block in seg["by_range"]["bands"].items():
            row = {**head(run), "Range": band, "mIoU": _percent(block.get("mIoU"))}
            row.update({SEG_LABELS[c]: _percent(dig(block, "IoU", c)) for c in SEG_CLASSES})
            rows.append(row)
        if seg.get("grid"):
            grids.setdefault(f"BEV grid {_grid_text(seg['grid'])}", []).append(run.label)
    cols = ["mIoU"] + [SEG_LABELS[c] for c in SEG_CLASSES]
    return finish(rows, ["Method", "Backbone", "Range"] + cols, title="Table IV by range (not in the paper)",
                  caption="mIoU ↑ and per-class IoU ↑ in %, over the cells whose centre lies in the band "
                          "(distance max(|x|, |y|) from the ego; a class without GT or prediction in a band shows -).",
                  formats=_fmt(cols, ".1f"), runs=with_bands, sections=("segmentation",),
                  notes=notes + grouped(grids))


def _percent(v) -> float | None:
    """A fraction as %, None where it is undefined (no GT and no prediction in the band)."""
    return None if v is None else 100 * float(v)


def _grid_text(grid) -> str:
    """metrics.json's segmentation grid ({range_m, hw, resolution_m, frame}) as one phrase."""
    if not isinstance(grid, dict) or "hw" not in grid:
        return str(grid)
    res = grid.get("resolution_m") or ["?", "?"]
    return (f"±{grid.get('range_m', '?')} m, {grid['hw'][0]} x {grid['hw'][1]} cells of "
            f"{res[0]:.2f} m x {res[1]:.2f} m ({grid.get('frame', 'ego frame')})")


def tracking_table(runs: list[Run]) -> pd.DataFrame:
    """Table V: AMOTA, AMOTP (m), recall, identity switches."""
    miss, rows = Missing(), []
    notes: list[str] = []
    runs = with_sections(runs, notes, "tracking")
    for run in runs:
        rows.append({**head(run), "AMOTA": miss.value(run, "tracking", "AMOTA"),
                     "AMOTP": miss.value(run, "tracking", "AMOTP"),
                     "Recall": miss.value(run, "tracking", "recall"),
                     "IDS": miss.value(run, "tracking", "IDS")})
    return finish(rows, ["Method", "Backbone", "AMOTA", "AMOTP", "Recall", "IDS"],
                  title="Table V: multi-object tracking", caption="AMOTA ↑, AMOTP (m) ↓, Recall ↑, IDS ↓.",
                  formats={"AMOTA": ".3f", "AMOTP": ".3f", "Recall": ".3f", "IDS": ".0f"},
                  runs=runs, sections=("tracking",), notes=notes + miss.notes())


def _is_default_tau(run: Run) -> bool:
    return run.tau is None or abs(run.tau - DEFAULT_RCA.tau) < 1e-9


def _is_default_alphas(run: Run) -> bool:
    """The paper's alphas; or an ablation variant that sets no `rca.alphas` (it keeps its checkpoint's, the
    paper's or those `train.fit_alphas` fitted: the shipped model's ablations are at its own alphas)."""
    if run.ablation.get("table") and "rca.alphas" not in (run.ablation.get("overrides") or {}):
        return True
    return run.alphas is None or max(abs(a - b) for a, b in zip(run.alphas, DEFAULT_RCA.alphas)) < 1e-9


def _full_architecture(run: Run) -> bool:
    return run.planner is not False and run.det_seg_head is not False


def _is_reference(run: Run) -> bool:
    """The default configuration: RCA and FILO on, default tau and alphas, every component on."""
    return run.rca is not False and run.filo is not False and _is_default_tau(run) and _is_default_alphas(run) \
        and _full_architecture(run)


ABLATE_FLAGS = {"VI": "--components", "VII": "--no-filo --no-rca", "VIII": "--tau 0.65,0.75,0.85", "IX": "--alpha-sweep"}


def variant_rows(runs: list[Run], table_id: str, fits, notes: list[str]) -> list[Run]:
    """Rows of ablation Table `table_id`: the variants ablation.json files under it (that `fits`), plus
    the first default-configuration variant as the reference row when the table has none. Runs
    that come with no ablation.json (plain runs) are kept wherever they `fits`."""
    if not any(r.ablation.get("table") for r in runs):
        return [r for r in runs if fits(r)]
    rows = [r for r in runs if r.ablation.get("table") == table_id and fits(r)]
    if not rows:
        notes.append(f"no variant of Table {table_id} among the ablations given (`rctad ablate {ABLATE_FLAGS[table_id]}`)")
    elif not any(_is_reference(r) for r in rows):
        ref = next((r for r in runs if _is_reference(r)), None)
        if ref is not None:
            rows.append(ref)
            notes.append(f"reference row (default configuration): '{ref.label}'")
    notes += [f"variant '{r.label}': {r.ablation['how']}" for r in rows
              if r.ablation.get("how") and r.ablation["how"] != "inference-time switch"]
    return rows


def components_table(runs: list[Run]) -> pd.DataFrame:
    """Table VI: RCA / Temporal Trajectory Planner / Det&Seg Head on or off -> mAP, NDS, IoU (%),
    ADE, FDE, EPA. Motion columns are the mean of car and pedestrian (this reproduces the paper's
    row 4 from its Table II). Detection/segmentation show "-" where the head is off.
    Rows: runs at the default tau and alphas with FILO on."""
    miss, rows, notes = Missing(), [], []
    runs = variant_rows(runs, "VI", lambda r: _is_default_tau(r) and _is_default_alphas(r) and r.filo is not False, notes)
    runs = with_sections(runs, notes, "detection", "segmentation", "motion")
    for run in runs:
        head_on = run.det_seg_head is not False
        row = {**head(run), "RCA": tick(run.rca), "Planner": tick(run.planner),
               "Det&Seg Head": tick(run.det_seg_head)}
        for col, sec, key in (("mAP", "detection", "mAP"), ("NDS", "detection", "NDS"), ("IoU", "segmentation", "mIoU")):
            row[col] = miss.value(run, sec, key, scale=100) if head_on else None
        for col, key in (("ADE", "minADE"), ("FDE", "minFDE"), ("EPA", "EPA")):
            pair = [miss.value(run, "motion", c, key) for c in ("car", "pedestrian")]
            row[col] = sum(pair) / 2 if None not in pair else None
        rows.append(row)
    cols = ["mAP", "NDS", "IoU", "ADE", "FDE", "EPA"]
    return finish(rows, ["Method", "Backbone", "RCA", "Planner", "Det&Seg Head"] + cols,
                  title="Table VI: component-wise ablation",
                  caption="✓ on, × off; mAP ↑, NDS ↑, IoU (mIoU) ↑ in %; ADE ↓, FDE ↓ (m), EPA ↑ "
                          "(mean of car and pedestrian); '-' not applicable.",
                  formats={**_fmt(cols[:3], ".1f"), **_fmt(cols[3:], ".2f")}, runs=runs,
                  sections=("detection", "segmentation", "motion"), notes=notes + miss.notes())


def rca_filo_table(runs: list[Run]) -> pd.DataFrame:
    """Table VII: Reliable Features (RCA) and FILO on or off -> NDS (%), at the default tau and alphas."""
    notes: list[str] = []
    runs = variant_rows(runs, "VII", lambda r: _is_default_tau(r) and _is_default_alphas(r) and _full_architecture(r), notes)
    runs = with_sections(runs, notes, "detection")
    miss = Missing()
    rows = [{**head(r), "RCA": tick(r.rca), "FILO": tick(r.filo),
             "NDS": miss.value(r, "detection", "NDS", scale=100)} for r in runs]
    return finish(rows, ["Method", "Backbone", "RCA", "FILO", "NDS"], title="Table VII: RCA and FILO",
                  caption="✓ on, × off; NDS ↑ in %. The paper's middle row (RCA ×, FILO ✓) has no run: FILO "
                          "(Eq. 5) buffers the frames RCA's routing accepts (Algorithm 1), so RCA off removes FILO too.",
                  formats={"NDS": ".1f"}, runs=runs,
                  sections=("detection",), notes=notes + miss.notes())


def tau_table(runs: list[Run]) -> pd.DataFrame:
    """Table VIII: reliability threshold tau -> mAP, NDS (%), RCA and FILO on, default alphas."""
    notes: list[str] = []
    runs = variant_rows(runs, "VIII", lambda r: r.rca is not False and r.filo is not False and _is_default_alphas(r)
                        and _full_architecture(r), notes)
    runs = sorted(runs, key=lambda r: (r.tau is None, r.tau or 0.0))
    runs = with_sections(runs, notes, "detection")
    miss = Missing()
    rows = [{**head(r), "τ": r.tau, "mAP": miss.value(r, "detection", "mAP", scale=100),
             "NDS": miss.value(r, "detection", "NDS", scale=100)} for r in runs]
    return finish(rows, ["Method", "Backbone", "τ", "mAP", "NDS"], title="Table VIII: reliability threshold",
                  caption="Threshold τ of Eq. 2's routing; mAP ↑, NDS ↑ in %.",
                  formats={"τ": ".2f", "mAP": ".1f", "NDS": ".1f"}, runs=runs, sections=("detection",),
                  notes=notes + miss.notes())


def alpha_variant(alphas: tuple[float, ...] | None) -> str | None:
    """Table IX's row name: which of alpha_1 / alpha_2 moved from the default, and which way."""
    if alphas is None:
        return None
    diff = [a - b for a, b in zip(alphas, DEFAULT_RCA.alphas)]
    if max(abs(d) for d in diff) < 1e-9:
        return "Selected (default)"
    i = 0 if abs(diff[0]) >= abs(diff[1]) else 1
    if abs(diff[i]) < 1e-9:
        return "other"
    return f"{'+' if diff[i] > 0 else '-'}α{i + 1}"


def alpha_table(runs: list[Run]) -> pd.DataFrame:
    """Table IX: the five Eq. 2 weights of each run -> NDS (%), RCA and FILO on, default tau."""
    notes: list[str] = []
    runs = variant_rows(runs, "IX", lambda r: r.rca is not False and r.filo is not False and _is_default_tau(r)
                        and _full_architecture(r), notes)
    runs = with_sections(runs, notes, "detection")
    miss, rows = Missing(), []
    for r in runs:
        row = {**head(r), "Variant": alpha_variant(r.alphas)}
        row.update({c: (r.alphas[i] if r.alphas else None) for i, c in enumerate(ALPHA_COLUMNS)})
        row["NDS"] = miss.value(r, "detection", "NDS", scale=100)
        rows.append(row)
    return finish(rows, ["Method", "Backbone", "Variant", *ALPHA_COLUMNS, "NDS"],
                  title="Table IX: sensitivity of α1 and α2",
                  caption="Weights of Eq. 2 used by each run; NDS ↑ in %.",
                  formats={**_fmt(ALPHA_COLUMNS, ".2f"), "NDS": ".1f"}, runs=runs,
                  sections=("detection",), notes=notes + miss.notes())


MEMORY_KINDS = {"cpu_peak_rss": "cpu_peak_rss, the peak RSS of the process that ran `rctad bench` (the model, its input "
                                "frames and the Python runtime; `rctad demo` runs it in a process of its own)",
                "cuda_max_allocated": "cuda_max_allocated, torch's peak of allocated GPU memory over the timed frames"}


def runtime_table(runs: list[Run]) -> pd.DataFrame:
    """Table X: peak memory (GB), latency (ms), GFLOPs, parameters (M), FPS, and the device."""
    miss, rows = Missing(), []
    notes: list[str] = []
    how: dict[str, list[str]] = {}
    runs = with_sections(runs, notes, "runtime")
    for r in runs:
        rows.append({**head(r), "Memory (GB)": miss.value(r, "runtime", "peak_memory_GB"),
                     "Latency (ms)": miss.value(r, "runtime", "latency_ms"),
                     "GFLOPs": miss.value(r, "runtime", "GFLOPs"), "Params (M)": miss.value(r, "runtime", "params_M"),
                     "FPS": miss.value(r, "runtime", "fps"),
                     "Device": dig(r.metrics, "runtime", "device") or dig(r.metrics, "run", "device"),
                     "Precision": dig(r.metrics, "runtime", "precision") or "fp32 (not recorded)"})
        rt = r.metrics.get("runtime") or {}
        if rt.get("iters") is not None:
            how.setdefault(f"{rt.get('warmup', '?')} warm-up + {rt['iters']} timed frames, memory = "
                           f"{MEMORY_KINDS.get(rt.get('memory_kind'), rt.get('memory_kind', 'peak'))}", []).append(r.label)
    cols = ["Memory (GB)", "Latency (ms)", "GFLOPs", "Params (M)", "FPS", "Device", "Precision"]
    df = finish(rows, ["Method", "Backbone"] + cols, title="Table X: runtime and memory",
                caption="Batch size 1, six images = one frame; peak memory ↓, latency ↓, FPS ↑.",
                formats={"Memory (GB)": ".2f", "Latency (ms)": ".1f", "GFLOPs": ".1f", "Params (M)": ".2f",
                         "FPS": ".1f"}, runs=runs, sections=("runtime",), notes=notes + miss.notes())
    if how:  # rctad bench records no protocol string: its warm-up, frame count and memory kind say how
        df.attrs["protocols"] = [f"runtime: batch size 1, {text}" for text in grouped(how)]
    return df


def task_table(task, runs: list[Run]) -> pd.DataFrame:
    """The generic table of a task-table row (rctad/evaluation/tasks.py) whose `report` names no paper
    table: one column per value of its console line (`Task.summary`), as metrics.json holds them."""
    notes: list[str] = []
    runs = with_sections(runs, notes, task.name)
    miss, rows = Missing(), []
    for run in runs:
        rows.append({**head(run), **{item.label: miss.value(run, task.name, *item.keys) for item in task.summary}})
    cols = [item.label for item in task.summary]
    return finish(rows, ["Method", "Backbone", *cols], title=f"Table {task.report}: {task.name}",
                  caption=f"{task.name}: {', '.join(cols)}, as metrics.json's \"{task.name}\" block holds them.",
                  formats={item.label: f".{item.digits}f" for item in task.summary if not item.raw}, runs=runs,
                  sections=(task.name,), notes=notes + miss.notes())


def task_tables() -> list:
    """The rows of the task table whose report table is none of `PAPER_TABLES`: `task_table` shows each,
    after Table X."""
    return [t for t in tasks.TASKS if t.report is not None and t.report not in PAPER_TABLES]


PAPER_TABLES = {"I": planning_table, "II": motion_table, "III": detection_table, "IV": segmentation_table,
                "V": tracking_table, "VI": components_table, "VII": rca_filo_table, "VIII": tau_table,
                "IX": alpha_table, "X": runtime_table}
VARIANT_TABLES = ("VI", "VII", "VIII", "IX")
EXTRA_TABLES = {"I": subset_planning_table, "IV": segmentation_range_table}  # printed after the paper table of the same id, when not None
