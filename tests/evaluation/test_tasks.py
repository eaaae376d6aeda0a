"""The task table (rctad/evaluation/tasks.py): one row per metrics.json task block; each block's record
(to_dict / from_dict) writes a real metrics.json back byte for byte; a row added to the table is
scored, checked, typed, summarised and reported without another file changing."""
import json
from dataclasses import dataclass

import numpy as np
import pytest

from conftest import EVAL_TASKS, HANDMADE_VERSION
from rctad.config import MAP_CLASSES, DataConfig
from rctad.data.build import load_records
from rctad.errors import UserError
from rctad.evaluation import tasks
from rctad.evaluation.block import same, typed
from rctad.evaluation.outputs import SamplePrediction
from rctad.evaluation.predictions import read_jsonl, write_predictions
from rctad.evaluation.results import RunMetrics
from rctad.evaluation.scoring import score_predictions
from rctad.evaluation.summary import format_metrics
from rctad.geometry import BevGrid
from rctad.schemas.predictions import Finite, Row, Token
from rctad.utils.io import atomic_write_json

VERSION, SPLIT = "v1.0-mini", "synth_val"
DATA = DataConfig(bev_hw=(20, 20))
GRID = BevGrid(DATA.bev_range, DATA.bev_hw)


def near_gt_predictions(records):
    """Every task's prediction from the GT, plans and agent futures moved 0.3 m (numbers that are not all 0 / 1)."""
    preds = []
    for k, rec in enumerate(records):
        b = rec.boxes
        keep = np.flatnonzero(b.num_pts > 0)
        boxes = np.concatenate([b.center, b.wlh, b.yaw[:, None], np.nan_to_num(b.velocity)], axis=1)[keep]
        motion = np.repeat(rec.agent_future[keep][:, None], 6, axis=1) + 0.3           # (N, 6, 12, 2)
        lines = [(MAP_CLASSES.index(c), p) for c, ps in rec.polylines.items() for p in ps]
        plan = np.asarray(rec.ego_future, dtype=np.float64) + 0.3
        preds.append(SamplePrediction(
            sample_token=rec.token, scene_name=rec.scene_name, frame_index=k, boxes=boxes, scores=np.ones(len(keep)),
            labels=b.label[keep], track_ids=np.array([b.instance[i] for i in keep], dtype=object), motion=motion,
            motion_scores=np.full((len(keep), 6), 1 / 6), command=rec.command, plan=plan,
            plans_per_command=np.repeat(plan[None], 3, axis=0), seg=rec.seg.astype(np.uint8),
            map_labels=np.array([lab for lab, _ in lines], int), map_scores=np.linspace(1.0, 0.5, len(lines)),
            map_points=np.array([p for _, p in lines]).reshape(len(lines), -1, 2)))
    return preds


@pytest.fixture(scope="module")
def metrics_file(small_dataroot, tmp_path_factory):
    """A run's metrics.json on the small set's synth_val, written the way `rctad eval` writes it: the
    prediction files, `score_predictions`, `RunMetrics` with the planner's inputs added, atomic JSON."""
    records = load_records(small_dataroot, VERSION, SPLIT, DATA)
    run = tmp_path_factory.mktemp("tasks") / "run"
    write_predictions(run / "predictions", near_gt_predictions(records), records, grid=GRID)
    metrics = RunMetrics.from_dict(score_predictions(run / "predictions", records, small_dataroot, VERSION, SPLIT,
                                                     protocols=("vad", "sparsedrive")))
    metrics.planning.planner_inputs = "the GT future, moved 0.3 m"
    metrics.run = {"name": "run", "split": SPLIT}
    atomic_write_json(run / "metrics.json", metrics.to_dict())
    return run / "metrics.json"


def test_the_table_has_one_row_per_task_in_metrics_json_order():
    assert tasks.names() == ("detection", "tracking", "planning", "motion", "segmentation", "mapping")
    assert set(tasks.names()) == set(EVAL_TASKS)
    assert tasks.files() == ("detection.json", "tracking.json", "planning.jsonl", "motion.jsonl",
                             "segmentation.npz", "mapping.jsonl")   # one file each, none shared
    from rctad.reports.tables import PAPER_TABLES
    reports = [t.report for t in tasks.TASKS if t.report is not None]
    assert len(set(reports)) == len(reports) and set(reports) <= set(PAPER_TABLES)   # mapping: no table yet
    for t in tasks.TASKS:
        assert t.stage in tasks.STAGES and t.summary and callable(t.record.from_dict) and callable(t.read)
        assert all((f.schema is None) == f.name.endswith(".npz") for f in t.files)
    assert [t.name for t in tasks.console_order()] == ["detection", "tracking", "segmentation", "mapping",
                                                       "motion", "planning"]


def test_each_task_record_writes_a_real_metrics_json_back_byte_for_byte(metrics_file):
    text = metrics_file.read_text()
    data = json.loads(text)
    for t in tasks.TASKS:
        block = data[t.name]
        assert isinstance(block, dict), f"{t.name} was not scored on the small set"
        record = t.record.from_dict(block)
        assert same(record.to_dict(), block), t.name
        assert json.dumps(record.to_dict()) == json.dumps(block), t.name
    metrics = RunMetrics.from_dict(data)
    for t in tasks.TASKS:
        assert isinstance(metrics.task(t.name), t.record) and getattr(metrics, t.name) is metrics.task(t.name)
    back = metrics_file.with_name("back.json")
    atomic_write_json(back, metrics.to_dict())
    assert back.read_bytes() == metrics_file.read_bytes()
    # typed access where readers dug by string paths
    assert metrics.planning.L2["avg"] == pytest.approx(0.3 * 2 ** 0.5, abs=1e-3)
    assert metrics.planning.planner_inputs == "the GT future, moved 0.3 m" and list(data["planning"])[-1] == "planner_inputs"
    assert metrics.motion.groups["car"].minADE == pytest.approx(0.3 * 2 ** 0.5, abs=1e-3)
    assert metrics.detection.NDS == metrics.nds and 0.0 < metrics.nds <= 1.0
    assert metrics.segmentation.miou == 1.0 and metrics.segmentation.by_range
    assert metrics.mapping.map == pytest.approx(1.0) and metrics.tracking.AMOTA >= 0.99


def test_a_block_of_another_shape_is_kept_as_the_dict_it_is(metrics_file):
    data = json.loads(metrics_file.read_text())
    older = {k: v for k, v in data["detection"].items() if k != "eval_set"}           # an older writer's block
    moved = {"NDS": data["detection"]["NDS"], **data["detection"]}                    # its keys in another order
    for block in (older, moved, {"mIoU": 0.5}):
        assert typed(tasks.get("detection").record, block) is block
    shapes = {**data, "detection": older, "segmentation": {"mIoU": 0.5}, "someone_else": [1]}
    metrics = RunMetrics.from_dict(shapes)
    assert metrics.detection is older and metrics.value("segmentation", "mIoU") == 0.5
    assert json.dumps(metrics.to_dict()) == json.dumps(shapes)


def test_the_console_summary_is_one_line_per_row(metrics_file):
    data = json.loads(metrics_file.read_text())
    lines = format_metrics(data).splitlines()
    labels = [t.label for t in tasks.console_order()]
    assert [line.split()[0] for line in lines[:len(labels)]] == labels and lines[len(labels)].startswith("RCA")
    assert lines[0] == (f"detection  mAP {data['detection']['mAP']:.3f}  NDS {data['detection']['NDS']:.3f}   "
                        f"[{data['detection']['protocol']}]")
    assert "(by range: 0-15 m 1.000" in lines[2] and "const-velocity L2 avg" in lines[5]


# ---- a task added through the table alone ----------------------------------------------------------

class FakeRow(Row):
    sample_token: Token
    value: Finite


@dataclass
class FakeMetrics:
    protocol: str
    mean: float
    num_samples: int

    def to_dict(self) -> dict:
        return {"protocol": self.protocol, "mean": self.mean, "num_samples": self.num_samples}

    @classmethod
    def from_dict(cls, d: dict) -> "FakeMetrics":
        return cls(d["protocol"], d["mean"], d["num_samples"])


def _score_fake(rows: list, ctx) -> FakeMetrics:
    known = {r.token for r in ctx.records}
    values = [r["value"] for r in rows if r["sample_token"] in known]
    return FakeMetrics("fake: the mean of the values", float(np.mean(values)), len(values))


FAKE = tasks.Task("fake", (tasks.PredictionFile("fake.jsonl", FakeRow),), lambda d: read_jsonl(d / "fake.jsonl"),
                  _score_fake, FakeMetrics, "prediction", "fake", (tasks.SummaryItem("mean", ("mean",)),),
                  show_protocol=True, report="F")


def test_a_task_added_to_the_table_is_scored_checked_typed_summarised_and_reported(monkeypatch, tmp_path,
                                                                                    handmade_dataroot):
    monkeypatch.setattr(tasks, "TASKS", (*tasks.TASKS, FAKE))
    records = load_records(handmade_dataroot, HANDMADE_VERSION, "hand_all", use_cache=False)
    pred = tmp_path / "run" / "predictions"
    pred.mkdir(parents=True)
    rows = [{"sample_token": r.token, "value": float(i % 2)} for i, r in enumerate(records)]
    (pred / "fake.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    m = score_predictions(pred, records, handmade_dataroot, HANDMADE_VERSION, "hand_all", protocols=())
    assert list(m)[:8] == [*EVAL_ORDER, "fake", "protocols"]
    assert m["fake"] == {"protocol": "fake: the mean of the values", "mean": 0.5, "num_samples": len(records)}
    assert all(m[name] is None for name in EVAL_ORDER)
    assert m["inputs"]["missing_samples"] == {"fake.jsonl": 0}
    assert isinstance(RunMetrics.from_dict(m).fake, FakeMetrics)
    text = format_metrics(m)
    assert "fake       mean 0.500   [fake: the mean of the values]" in text.splitlines()
    assert text.index("motion ") < text.index("fake ") < text.index("planning ")

    atomic_write_json(tmp_path / "run" / "metrics.json", m)
    from rctad.reports.markdown import write_report
    from rctad.reports.runs import check_report_path
    check_report_path(tmp_path / "run")      # its only scored block is the new task's: still an rctad run
    report = write_report([tmp_path / "run"], tmp_path / "report.md").read_text()
    assert "### Table F: fake" in report and "| 0.500 |" in report.split("### Table F: fake")[1]

    (pred / "fake.jsonl").write_text("".join(json.dumps({**r, "value": "high"}) + "\n" for r in rows))
    with pytest.raises(UserError, match="fake.jsonl"):   # its schema is checked with the others
        score_predictions(pred, records, handmade_dataroot, HANDMADE_VERSION, "hand_all", protocols=())


EVAL_ORDER = ("detection", "tracking", "planning", "motion", "segmentation", "mapping")
