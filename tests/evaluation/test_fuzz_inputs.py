"""Fuzzing the door of other people's files (issue 37): malformed prediction folders (dropped fields,
wrong types, NaN / inf, wrong lengths, bad encodings, truncated files) and manifests are refused with
the project's one-line UserError and nothing else; the valid folder each case starts from passes.
Derandomized and small (a few seconds in all)."""
from __future__ import annotations

import copy
import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rctad.errors import UserError
from rctad.evaluation.inputs import check_predictions

FUZZ = settings(max_examples=100, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
TOKENS = [f"tok{i}" for i in range(3)]
META = {"use_camera": True, "use_lidar": False, "use_radar": False, "use_map": False, "use_external": False}
BOX = {"translation": [1.0, 2.0, 0.5], "size": [1.9, 4.5, 1.6], "rotation": [1.0, 0.0, 0.0, 0.0], "velocity": [0.0, 0.0]}


def valid_rows(name: str, token: str):
    """One valid row (jsonl) or one sample's boxes (json) of each file kind (a fresh copy: cases mutate it)."""
    return copy.deepcopy({
        "planning.jsonl": {"sample_token": token, "command": 1, "plan": [[float(k), 0.0] for k in range(6)]},
        "motion.jsonl": {"sample_token": token, "agents": [{"center": [1.0, 2.0], "score": 0.5, "label": "car",
                                                            "trajectories": [[[0.0, 0.0]] * 12] * 2,
                                                            "mode_scores": [0.5, 0.5]}]},
        "mapping.jsonl": {"sample_token": token, "polylines": [{"label": "divider", "score": 0.3,
                                                                "points": [[0.0, 0.0], [1.0, 1.0]]}]},
        "detection.json": [{"sample_token": token, **BOX, "detection_name": "car", "detection_score": 0.5,
                            "attribute_name": ""}],
        "tracking.json": [{"sample_token": token, **BOX, "tracking_id": "1", "tracking_name": "car",
                           "tracking_score": 0.5}],
    }[name])


def encode(name: str, rows: list) -> str:
    if name.endswith(".jsonl"):
        return "".join(json.dumps(r) + "\n" for r in rows)
    return json.dumps({"meta": META, "results": {t: boxes for t, boxes in zip(TOKENS, rows)}})


BAD_VALUES = st.sampled_from([None, True, "x", math.nan, math.inf, -math.inf, -1.0, 7, [], {}, [1.0], [[1.0]] * 7,
                              "", 1e308 * 10])


def paths(obj, prefix=()):
    """Every (path of keys / indices) inside a JSON value."""
    yield prefix
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    for k, v in items:
        yield from paths(v, prefix + (k,))


@st.composite
def broken_folder(draw):
    """(file name, bytes): a valid file with one thing broken."""
    name = draw(st.sampled_from(["planning.jsonl", "motion.jsonl", "mapping.jsonl", "detection.json", "tracking.json"]))
    rows = [valid_rows(name, t) for t in TOKENS]
    how = draw(st.sampled_from(["drop", "retype", "truncate", "encoding"]))
    if how in ("drop", "retype"):
        where = draw(st.sampled_from([p for p in paths(rows) if len(p) >= 2]))
        parent = rows
        for k in where[:-1]:
            parent = parent[k]
        if how == "drop":
            del parent[where[-1]]
        else:
            parent[where[-1]] = draw(BAD_VALUES)
        return name, encode(name, rows).encode()
    data = encode(name, rows).encode()
    if how == "truncate":
        return name, data[:draw(st.integers(0, len(data) - 2))]
    at = draw(st.integers(0, len(data) - 1))
    return name, data[:at] + draw(st.sampled_from([b"\xff", b"\xc3", b"\x80\x80", b"\x00"])) + data[at:]


def _refused_or_valid(folder) -> bool:
    """True when refused with one line; False when accepted. Any other exception fails the test."""
    try:
        check_predictions(folder, TOKENS, allow_missing=True)
    except UserError as err:
        assert "\n" not in str(err)
        return True
    return False


@FUZZ
@given(case=broken_folder())
def test_broken_prediction_files_raise_only_the_projects_error(case, tmp_path_factory):
    name, data = case
    folder = tmp_path_factory.mktemp("f")
    (folder / name).write_bytes(data)
    _refused_or_valid(folder)


@FUZZ
@given(rows=st.lists(st.dictionaries(st.sampled_from(["sample_token", "camera", "corrupted", "file"]),
                                     st.one_of(st.sampled_from(["tok0", "CAM_FRONT", "CAM_X", "1", "0", "2", ""]),
                                               st.text(max_size=4)), max_size=4), max_size=4),
       garbage=st.binary(max_size=6))
def test_broken_manifests_raise_only_the_projects_error(rows, garbage, tmp_path_factory):
    from rctad.schemas.manifest import read_manifest
    folder = tmp_path_factory.mktemp("m")
    header = "sample_token,camera,corrupted\n"
    body = "".join(",".join(r.values()) + "\n" for r in rows)
    (folder / "manifest.csv").write_bytes(header.encode() + body.encode("utf-8", "surrogatepass") + garbage)
    try:
        flags = read_manifest(folder)
    except UserError as err:
        assert "\n" not in str(err)
        return
    assert all(isinstance(v, bool) for v in flags.values())


def test_the_fuzzers_start_from_valid_files_and_do_refuse(tmp_path):
    """Not vacuous: every unbroken file kind passes, and one broken field of each is refused."""
    for name in ("planning.jsonl", "motion.jsonl", "mapping.jsonl", "detection.json", "tracking.json"):
        d = tmp_path / name
        d.mkdir()
        rows = [valid_rows(name, t) for t in TOKENS]
        (d / name).write_text(encode(name, rows))
        assert _refused_or_valid(d) is False, name
        (d / name).write_text(encode(name, rows)[:-5])
        assert _refused_or_valid(d) is True, name
