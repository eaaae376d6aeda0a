"""The metrics.json record (rctad/evaluation/results.py): every writer's shape reads back to the same
bytes, and `dig` / `value` return None where a level is absent."""
import json

from rctad.evaluation.results import RunMetrics, dig

TASK_BLOCKS = {"detection": {"NDS": 0.5, "mAP": 0.25}, "tracking": None, "planning": {"L2": {"avg": 1.5}},
               "motion": None, "segmentation": {"mIoU": 0.3, "IoU": {"drivable_area": 0.6}}, "mapping": None}
EVAL = {**TASK_BLOCKS, "protocols": {"planning": {}}, "inputs": {"detection.json": "ok"},
        "run": {"name": "x", "corruption": {"type": "fog", "severity": 3}}, "reliability": {"auroc": 0.7}}
SCORE = {**TASK_BLOCKS, "protocols": {}, "inputs": {}}
BENCH = {"run": {"name": "b"}, "runtime": {"latency_ms": 12.0}}


def test_every_writers_shape_round_trips_byte_for_byte():
    for shape in (EVAL, SCORE, BENCH, {**SCORE, "someone_else": [1, 2]}):
        back = RunMetrics.from_dict(json.loads(json.dumps(shape))).to_dict()
        assert json.dumps(back) == json.dumps(shape)


def test_typed_access():
    m = RunMetrics.from_dict(EVAL)
    assert (m.nds, m.map, m.value("planning", "L2", "avg")) == (0.5, 0.25, 1.5)
    assert m.corruption == {"type": "fog", "severity": 3}
    assert m.value("tracking", "AMOTA") is None and m.value("reliability", "auroc") == 0.7
    assert RunMetrics.from_dict(BENCH).nds is None and RunMetrics.from_dict({}).corruption is None
    assert dig({"a": {"b": None}}, "a", "b", "c") is None and dig({"a": [1]}, "a", "b") is None
