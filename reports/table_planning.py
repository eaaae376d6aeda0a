"""Table I (open-loop planning) from metrics.json's `planning` block, as rctad.evaluation.planning writes it:
{"protocol", "collision_variant", "ego_status_input", "L2", "collision", "uniad" | "vad" (the other
protocol), "baseline_cv" (constant velocity: "protocol", "L2", "collision"), "per_step", "num_samples",
"num_skipped", "num_missing", "planner_inputs" (a sentence set by rctad.evaluation.runner)}.

Rows per run: one per reference protocol in `protocols.planning` (vad first: the paper's Table I
protocol; docs/protocols.md), then the toolkit's own ego-frame block (its averaged and at-step
reductions), and the constant-velocity baseline where present. Where a run scored pdm-open, its row
fills the NC / DAC / TTC / EP / C / PDMS columns (percent) and two rows follow: pdm-open's constant
velocity and the human (GT) plan on the same frames. A bev-planner-curb row fills the Curb 1s / 2s / 3s
columns (BEV-Planner's curb collision rate, percent). A run evaluated with --planning-probe adds a
"blind cameras" and a "no ego status" row (perception_dependence: L2 Avg, NC / DAC / PDMS, and how far
the plans moved from the clean ones). The last column says what ego status the
planner saw: "yes" where velocity / acceleration were inputs (`ego_status_input`, e.g. the ego-status
MLP baseline), "past positions only" where only past ego positions were. The baseline is no
network, so its Backbone is "-", and its collision columns are filled only from
`baseline_cv.collision` ("-" with a note where metrics.json gives L2 only).
"""
from __future__ import annotations

import pandas as pd

from rctad.evaluation.results import dig
from rctad.reports.cells import Missing, finish, grouped, head
from rctad.reports.runs import Run

HORIZONS = ("1s", "2s", "3s", "avg")
UNIAD_PROTOCOL = "UniAD (value at t)"
CV_LABEL = "constant-velocity baseline"
EGO_STATUS = "Ego status used"


def _col(metric: str, horizon: str) -> str:
    """'L2', '1s' -> 'L2 1s'; 'avg' -> 'Avg' as the paper heads it."""
    return f"{metric} {'Avg' if horizon == 'avg' else horizon}"


L2_COLUMNS = [_col("L2", h) for h in HORIZONS]
COLLISION_COLUMNS = [_col("Collision", h) for h in HORIZONS]
PDM = "pdm-open"
PDM_COLUMNS = ["NC", "DAC", "TTC", "EP", "C", "PDMS"]   # pdm-open's means, in percent as NAVSIM prints them
GT_LABEL = "human (GT plan)"
CURB = "bev-planner-curb"
CURB_COLUMNS = ["Curb 1s", "Curb 2s", "Curb 3s"]        # BEV-Planner's curb collision rate (%)
MOVED = "Plan moved (m)"                                  # perception probe: mean displacement from the clean plans
PROBE_LABELS = {"blind_cameras": "blind cameras", "no_ego_status": "no ego status"}


def _pdm_cells(block: dict | None) -> dict:
    """pdm-open means (fractions in metrics.json) -> percent cells; '-' where absent."""
    block = block or {}
    return {c: (100.0 * block[c] if isinstance(block.get(c), (int, float)) else None) for c in PDM_COLUMNS}


def with_sections(runs: list[Run], notes: list[str], *sections: str) -> list[Run]:
    """The runs that hold at least one of `sections` (a missing run is kept: it shows "-");
    the others are left out of the table with one note, except where the absence is by design (a
    `rctad bench` run has no task metrics, an eval run no runtime)."""
    keep = [r for r in runs if r.missing or any(r.metrics.get(s) for s in sections)]
    by_design = (lambda r: not r.is_bench) if sections == ("runtime",) else (lambda r: r.is_bench)
    left = [r.label for r in runs if r not in keep and not by_design(r)]
    if left:
        notes.append(f"left out (no {' / '.join(sections)} metrics): {', '.join(left)}")
    return keep


def _metric_row(run: Run, miss: Missing, sub: tuple[str, ...], protocol) -> dict:
    row = {**head(run), "Protocol": protocol}
    row.update({c: miss.value(run, "planning", *sub, "L2", h) for c, h in zip(L2_COLUMNS, HORIZONS)})
    row.update({c: miss.value(run, "planning", *sub, "collision", h) for c, h in zip(COLLISION_COLUMNS, HORIZONS)})
    return row


def _cv_row(run: Run, miss: Missing, l2_only: list[str]) -> dict:
    """The constant-velocity row: L2 from baseline_cv.L2, collision only where baseline_cv.collision exists."""
    cv = dig(run.metrics, "planning", "baseline_cv") or {}
    row = {"Method": f"{run.label}: {CV_LABEL}", "Backbone": None,
           "Protocol": cv.get("protocol") or dig(run.metrics, "planning", "protocol")}
    row.update({c: miss.value(run, "planning", "baseline_cv", "L2", h) for c, h in zip(L2_COLUMNS, HORIZONS)})
    if isinstance(cv.get("collision"), dict):
        row.update({c: miss.value(run, "planning", "baseline_cv", "collision", h)
                    for c, h in zip(COLLISION_COLUMNS, HORIZONS)})
    else:
        row.update({c: None for c in COLLISION_COLUMNS})
        l2_only.append(run.label)
    return row


def _protocol_rows(run: Run, miss: Missing) -> list[dict]:
    """One row per reference protocol of metrics.json `protocols.planning` (rctad.evaluation.protocols),
    the default (vad, the paper's Table I protocol) first, each labelled with its protocol."""
    blocks = dig(run.metrics, "protocols", "planning") or {}
    rows = []
    for name in sorted(blocks, key=lambda n: (n != "vad", n)):
        row = {**head(run), "Protocol": blocks[name].get("protocol") or name}
        if name == PDM:
            row.update(_pdm_cells(blocks[name]))
        elif name == CURB:
            rates = blocks[name].get("curb_collision") or {}
            row.update({c: rates.get(c.split()[1]) for c in CURB_COLUMNS})
        else:
            for metric, cols in (("L2", L2_COLUMNS), ("collision", COLLISION_COLUMNS)):
                row.update({c: miss.value(run, "protocols", "planning", name, metric, h) for c, h in zip(cols, HORIZONS)})
        rows.append(row)
    return rows


def _pdm_reference_rows(run: Run) -> list[dict]:
    """pdm-open's constant-velocity and GT-plan rows (the same frames as the run's plans)."""
    block = dig(run.metrics, "protocols", "planning", PDM) or {}
    rows = []
    for key, label, status in (("baseline_cv", CV_LABEL, "past positions only"), ("gt_plan", GT_LABEL, None)):
        if isinstance(block.get(key), dict):
            rows.append({"Method": f"{run.label}: {label}", "Backbone": None, "Protocol": block.get("protocol"),
                         **_pdm_cells(block[key]), EGO_STATUS: status})
    return rows


def _probe_rows(run: Run) -> list[dict]:
    """`rctad eval --planning-probe` rows: the same frames planned blind / without ego status (metrics.json
    perception_dependence): L2 Avg of the rctad protocol, pdm-open's NC / DAC / PDMS, the plan displacement."""
    block = run.metrics.get("perception_dependence") or {}
    rows = []
    for key, label in PROBE_LABELS.items():
        b = block.get(key)
        if not isinstance(b, dict):
            continue
        row = {"Method": f"{run.label}: {label}", "Backbone": None, "Protocol": "perception probe (rctad L2, pdm-open)",
               _col("L2", "avg"): b.get("L2_avg"), MOVED: dig(b, "displacement", "mean_m")}
        row.update({k: v for k, v in _pdm_cells(b).items() if k in ("NC", "DAC", "PDMS")})
        rows.append(row)
    return rows


def _ego_status(run: Run) -> str | None:
    flag = dig(run.metrics, "planning", "ego_status_input")
    return None if flag is None else ("yes" if flag else "past positions only")


def _rows_of(run: Run, miss: Missing, l2_only: list[str]) -> list[dict]:
    plan = run.metrics.get("planning") or {}
    rows = _protocol_rows(run, miss) + [_metric_row(run, miss, (), plan.get("protocol"))]
    for other in ("uniad", "vad"):  # the second protocol, whichever is not the default
        if isinstance(plan.get(other), dict):
            proto = plan[other].get("protocol") or (UNIAD_PROTOCOL if other == "uniad" else other)
            rows.append(_metric_row(run, miss, (other,), proto))
    for row in rows:
        row[EGO_STATUS] = _ego_status(run)
    if isinstance(plan.get("baseline_cv"), dict) and plan["baseline_cv"].get("L2"):
        rows.append({**_cv_row(run, miss, l2_only), EGO_STATUS: "past positions only"})
    return rows + _pdm_reference_rows(run) + _probe_rows(run)


def planner_input_lines(runs: list[Run]) -> list[str]:
    """`planning.planner_inputs` verbatim, once per distinct sentence (naming the runs only when the
    runs disagree); runs without it fall back to `ego_status_input`."""
    said: dict[str, list[str]] = {}
    for run in runs:
        text = dig(run.metrics, "planning", "planner_inputs")
        if isinstance(text, str) and text.strip():
            said.setdefault(text.strip(), []).append(run.label)
        elif dig(run.metrics, "planning", "ego_status_input") is not None:
            flag = "is" if run.metrics["planning"]["ego_status_input"] else "is not"
            said.setdefault(f"ego status {flag} a planner input (ego_status_input; no planner_inputs recorded)",
                            []).append(run.label)
    if len(said) == 1:
        return [next(iter(said))]
    return [f"{text} (runs: {', '.join(names)})" for text, names in said.items()]


def _sample_notes(runs: list[Run]) -> list[str]:
    """How many samples each run's planning numbers average over, and why the others were not scored."""
    seen: dict[str, list[str]] = {}
    for run in runs:
        plan = run.metrics.get("planning") or {}
        n = plan.get("num_samples")
        if n is None:
            continue
        parts = [f"{int(n)} sample(s) scored"]
        if plan.get("num_skipped"):
            parts.append(f"{int(plan['num_skipped'])} skipped (incomplete 3 s GT future)")
        if plan.get("num_missing"):
            parts.append(f"{int(plan['num_missing'])} without a prediction")
        if plan.get("collision_variant"):
            parts.append(f"collision: {plan['collision_variant']}")
        seen.setdefault("planning: " + "; ".join(parts), []).append(run.label)
    return grouped(seen)


def planning_table(runs: list[Run]) -> pd.DataFrame:
    """Table I: L2 (m) and collision rate (%) at 1/2/3 s and their average, one row per protocol
    plus the constant-velocity baseline (module doc)."""
    miss, rows, notes, l2_only = Missing(), [], [], []
    runs = with_sections(runs, notes, "planning")
    for run in runs:
        rows += [_metric_row(run, miss, (), None)] if run.missing else _rows_of(run, miss, l2_only)
    if l2_only:
        notes.append(f"{CV_LABEL}: metrics.json gives its L2 only, so its collision columns show '-' "
                     f"(runs: {', '.join(l2_only)})")
    if any(r["Method"].endswith(CV_LABEL) for r in rows):
        notes.append(f"{CV_LABEL}: the ego displacement over the last 0.5 s (from the past ego positions) "
                     "repeated over the horizon; no network, hence no backbone")
    pdm = [c for c in PDM_COLUMNS + CURB_COLUMNS + [MOVED] if any(r.get(c) is not None for r in rows)]   # only where scored
    df = finish(rows, ["Method", "Backbone", "Protocol"] + L2_COLUMNS + COLLISION_COLUMNS + pdm + [EGO_STATUS],
                title="Table I: open-loop planning",
                caption="L2 (m) ↓ and collision rate (%) ↓ at 1 s, 2 s, 3 s; Avg = mean of the three."
                        + (" NC / DAC / TTC / EP / C / PDMS (%) ↑: pdm-open, NAVSIM v1.1's PDM score (docs/protocols.md)."
                           if set(pdm) & set(PDM_COLUMNS) else "")
                        + (" Curb (%) ↓: BEV-Planner's curb collision rate." if set(pdm) & set(CURB_COLUMNS) else "")
                        + (f" {MOVED}: mean distance of the probe's plans from the clean ones (blind cameras: "
                           "every camera black; no ego status: past ego positions zeroed)." if MOVED in pdm else ""),
                formats={c: ".2f" for c in L2_COLUMNS + COLLISION_COLUMNS + CURB_COLUMNS + [MOVED]}
                        | {c: ".1f" for c in PDM_COLUMNS},
                runs=runs,
                sections=("planning",),
                notes=notes + _sample_notes(runs) + miss.notes())
    df.attrs["inputs"] = planner_input_lines(runs)
    return df
