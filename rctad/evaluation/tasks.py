"""The task table: one row per metric task of metrics.json (docs/interfaces.md §3-4), read by every
place that goes through the tasks, so that a task is declared here once.

A row (`Task`) names the task's metrics.json block, its prediction file(s) in predictions/ (each with
the schema `rctad.evaluation.inputs` checks it against), the reader that turns its file(s) into what
its scorer takes, the scorer, the record type of its block (`to_dict` / `from_dict`,
rctad/evaluation/block.py), its line in the console summary (`rctad eval`, `rctad score`), and the
table of `rctad report` that shows it. Its readers:
- `rctad.evaluation.scoring.score_predictions`: the blocks, scored in the table's order, which is
  metrics.json's key order;
- `rctad.evaluation.inputs.check_predictions`: the files of every row (the .jsonl rows first, then the
  archives, then the devkit submissions, each group in the table's order: the order of
  metrics.json's `inputs.missing_samples`);
- `rctad.evaluation.results.RunMetrics`: reads each block back as its record;
- `rctad.evaluation.summary.format_metrics`: one line per row, ordered by `stage` (perception,
  prediction, planning), the table's order within a stage;
- `rctad.reports`: which sections make a run (`Run.is_bench`, `check_report_path`), and a generic
  table for a row whose `report` names no paper table (rctad.reports.tables.task_table).
The reference-exact protocols (vad, uniad, sparsedrive, pdm-open, bev-planner-curb) are not rows: they
score the planning and motion files side by side into the "protocols" block
(rctad.evaluation.protocols, its own table `PROTOCOLS`).

Consumers read `TASKS` (and `names()`, `files()`) at call time, so a test may add a row.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from rctad.evaluation import detection, mapping, motion, planning, segmentation, tracking
from rctad.evaluation.block import as_dict
from rctad.evaluation.predictions import (read_ego_plans, read_json, read_mapping, read_motion,
                                          read_segmentation)
from rctad.schemas.predictions import DetectionSubmission, MappingRow, MotionRow, PlanRow, TrackingSubmission

STAGES = ("perception", "prediction", "planning")   # the console summary's order of rows


@dataclass(frozen=True)
class ScoringContext:
    """What a scorer may need beside its predictions: the split's records and where its GT lives."""

    pred_dir: Path
    records: Sequence
    dataroot: str
    version: str
    split: str
    planning_protocol: str = planning.PROTOCOL_AVERAGED
    ego_status_input: bool = False


@dataclass(frozen=True)
class PredictionFile:
    """One file under predictions/; `schema`: the pydantic model its rows (.jsonl) or its document (.json)
    are checked against before scoring (rctad.schemas.predictions); None for an archive (.npz), which
    its reader checks (rctad.schemas.segmentation)."""

    name: str
    schema: type | None = None


def _f(v, digits: int = 3) -> str:
    return "-" if v is None else f"{float(v):.{digits}f}"


def _dig(block: Any, keys: Sequence[str]) -> Any:
    data = as_dict(block)
    for key in keys:
        if not isinstance(data, dict) or data.get(key) is None:
            return None
        data = data[key]
    return data


@dataclass(frozen=True)
class SummaryItem:
    """One value of a task's console line ("mAP 0.287"), and a column of its generic report table."""

    label: str
    keys: tuple[str, ...]     # the value's path inside the task's block
    digits: int = 3
    unit: str = ""            # printed after the value: " m", " %"
    raw: bool = False         # printed as it is (a count such as IDS), not rounded

    def text(self, block: Any) -> str:
        v = _dig(block, self.keys)
        shown = ("-" if v is None else str(v)) if self.raw else _f(v, self.digits)
        return f"{self.label} {shown}{self.unit}"


@dataclass(frozen=True)
class Task:
    """One metric task; see the module doc for who reads which field."""

    name: str                                   # metrics.json block
    files: tuple[PredictionFile, ...]           # under predictions/; the task is scored where one is present
    read: Callable[[Path], Any]                 # predictions/ -> the scorer's input; None: leave it unscored
    score: Callable[[Any, ScoringContext], Any]  # -> the block's record (or None: nothing to score)
    record: type                                # the block's record: to_dict / from_dict
    stage: str                                  # one of STAGES
    label: str                                  # the console line's first word
    summary: tuple[SummaryItem, ...]            # the console line's values
    show_protocol: bool = False                 # the line ends with the block's protocol in brackets
    summary_tail: Callable[[dict], str] | None = None   # what the line adds after them
    report: str | None = None                   # rctad report's table of it: a PAPER_TABLES id (I-X), another
                                                # id for a generic table of `summary` (after Table X), or None

    @property
    def file_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.files)

    def present(self, pred_dir: Path) -> bool:
        return any((Path(pred_dir) / f.name).is_file() for f in self.files)

    def score_folder(self, ctx: ScoringContext) -> dict | None:
        """The task's block from the files in `ctx.pred_dir` (checked before), None where it is not scored."""
        data = self.read(ctx.pred_dir) if self.present(ctx.pred_dir) else None
        return None if data is None else as_dict(self.score(data, ctx))

    def summary_line(self, block: Any) -> str:
        """The task's console line from its block (a record, a dict of any shape, or None)."""
        line = f"{self.label:<10} " + "  ".join(item.text(block) for item in self.summary)
        if self.show_protocol:
            line += f"   [{_dig(block, ('protocol',)) or '-'}]"
        return line + (self.summary_tail(as_dict(block) or {}) if self.summary_tail else "")


# ---- the rows' readers, scorers and line tails -------------------------------------------------------

def _read_detection(d: Path):
    return read_json(d / "detection.json")


def _read_tracking(d: Path):
    return read_json(d / "tracking.json")


def _read_planning(d: Path):
    return read_ego_plans(d / "planning.jsonl")


def _read_motion(d: Path):
    return read_motion(d / "motion.jsonl")


def _read_segmentation(d: Path):
    return read_segmentation(d / "segmentation.npz")


def _read_mapping(d: Path):
    return read_mapping(d / "mapping.jsonl")


def _score_detection(submission: dict, ctx: ScoringContext):
    return detection.evaluate_detection(submission, ctx.dataroot, ctx.version, ctx.split)


def _score_tracking(submission: dict, ctx: ScoringContext):
    return tracking.evaluate_tracking(submission, ctx.dataroot, ctx.version, ctx.split)


def _score_planning(plans: dict, ctx: ScoringContext):
    return planning.evaluate_planning(ctx.records, plans, ctx.planning_protocol, ctx.ego_status_input)


def _score_motion(agents: dict, ctx: ScoringContext):
    return motion.evaluate_motion(ctx.records, agents)


def _score_segmentation(saved: tuple, ctx: ScoringContext):
    return segmentation.evaluate_saved(ctx.pred_dir / "segmentation.npz", *saved, ctx.records)


def _score_mapping(polylines: dict, ctx: ScoringContext):
    return mapping.evaluate_mapping(ctx.records, polylines)


def _by_range(block: dict) -> str:
    """'  (by range: 0-15 m 0.552, ...)' from the segmentation breakdown, or '' without one."""
    bands = _dig(block, ("by_range", "bands")) or {}
    parts = [f"{name} {_f(band.get('mIoU'))}" for name, band in bands.items()]
    return f"  (by range: {', '.join(parts)})" if parts else ""


def _constant_velocity(block: dict) -> str:
    """'   const-velocity L2 avg 0.944 m' where the planning block holds the baseline."""
    cv = _dig(block, ("baseline_cv",))
    return f"   const-velocity L2 avg {_f(_dig(cv, ('L2', 'avg')))} m" if cv else ""


TASKS: tuple[Task, ...] = (
    Task("detection", (PredictionFile("detection.json", DetectionSubmission),), _read_detection, _score_detection,
         detection.DetectionResult, "perception", "detection",
         (SummaryItem("mAP", ("mAP",)), SummaryItem("NDS", ("NDS",))), show_protocol=True, report="III"),
    Task("tracking", (PredictionFile("tracking.json", TrackingSubmission),), _read_tracking, _score_tracking,
         tracking.TrackingResult, "perception", "tracking",
         (SummaryItem("AMOTA", ("AMOTA",)), SummaryItem("AMOTP", ("AMOTP",)), SummaryItem("IDS", ("IDS",), raw=True)),
         report="V"),
    Task("planning", (PredictionFile("planning.jsonl", PlanRow),), _read_planning, _score_planning,
         planning.PlanningMetrics, "planning", "planning",
         (SummaryItem("L2 avg", ("L2", "avg"), unit=" m"), SummaryItem("collision avg", ("collision", "avg"), 2, " %")),
         show_protocol=True, summary_tail=_constant_velocity, report="I"),
    Task("motion", (PredictionFile("motion.jsonl", MotionRow),), _read_motion, _score_motion,
         motion.MotionResult, "prediction", "motion",
         (SummaryItem("car minADE", ("car", "minADE")), SummaryItem("ped minADE", ("pedestrian", "minADE"))),
         report="II"),
    Task("segmentation", (PredictionFile("segmentation.npz"),), _read_segmentation, _score_segmentation,
         segmentation.SegmentationResult, "perception", "segment.", (SummaryItem("mIoU", ("mIoU",)),),
         summary_tail=_by_range, report="IV"),
    Task("mapping", (PredictionFile("mapping.jsonl", MappingRow),), _read_mapping, _score_mapping,
         mapping.MappingResult, "perception", "mapping", (SummaryItem("mAP", ("mAP",)),), report=None),
)


def names() -> tuple[str, ...]:
    """The tasks' metrics.json blocks, in the table's order."""
    return tuple(t.name for t in TASKS)


def files() -> tuple[str, ...]:
    """Every prediction file of the table, in its order."""
    return tuple(f.name for t in TASKS for f in t.files)


def get(name: str) -> Task | None:
    return next((t for t in TASKS if t.name == name), None)


def console_order() -> list[Task]:
    """The rows in the console summary's order: by `stage`, the table's order within a stage."""
    return sorted(TASKS, key=lambda t: STAGES.index(t.stage))
