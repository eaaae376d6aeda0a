"""Schema checks of a dataroot's tables (issue 19): every damage named with its table file and record."""
from __future__ import annotations

import json
import shutil

import pytest
from conftest import HANDMADE_VERSION as V

from rctad.data.nusc import open_nuscenes
from rctad.errors import UserError


def _copy(handmade_dataroot, tmp_path):
    root = tmp_path / "d"
    shutil.copytree(handmade_dataroot / V, root / V)
    (root / "maps").symlink_to(handmade_dataroot / "maps")
    return root


def _edit(root, table, fn):
    path = root / V / f"{table}.json"
    path.write_text(json.dumps(fn(json.loads(path.read_text()))))


def _first(**changes):
    return lambda rows: [dict(rows[0], **changes)] + rows[1:]


def _drop(key):
    return lambda rows: [{k: v for k, v in rows[0].items() if k != key}] + rows[1:]


CASES = {
    "missing translation": ("ego_pose", _drop("translation"), r"ego_pose.json: record 0 .* lacks 'translation'"),
    "missing intrinsic": ("calibrated_sensor", _drop("camera_intrinsic"), r"calibrated_sensor.json: record 0 .* lacks 'camera_intrinsic'"),
    "not a list": ("sample", lambda rows: {"rows": rows}, r"sample.json must hold a JSON list of records, found a dict"),
    "record not an object": ("scene", lambda rows: ["x"] + rows, r"scene.json: record 0 .* is a str, not an object"),
    "dangling ego pose": ("sample_data", _first(ego_pose_token="deadbeef"), r"names ego_pose_token 'deadbeef', which is no record of ego_pose.json"),
    "dangling attribute": ("sample_annotation", _first(attribute_tokens=["nope"]), r"names attribute_tokens \['nope'\]"),
    "nan pose": ("ego_pose", _first(translation=[float("nan"), 0.0, 0.0]), r"ego_pose.json: record 0 .* must be 3 finite numbers"),
    "short rotation": ("calibrated_sensor", _first(rotation=[1.0, 0.0]), r"rotation \[1.0, 0.0\]; it must be 4 finite"),
    "bad intrinsic": ("calibrated_sensor", _first(camera_intrinsic=[[1.0, 0.0], [0.0, 1.0]]), r"it must be \[\] \(not a camera\) or 3 x 3"),
    "not json": ("log", None, r"log.json is not valid JSON"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_damaged_tables_are_named_by_file_and_record(case, handmade_dataroot, tmp_path):
    root = _copy(handmade_dataroot, tmp_path)
    table, fn, message = CASES[case]
    if fn is None:
        (root / V / f"{table}.json").write_text("[{not json")
    else:
        _edit(root, table, fn)
    with pytest.raises(UserError, match=message) as err:
        open_nuscenes(root, V)
    assert "\n" not in str(err.value) and "rctad synth" in str(err.value)


def test_intact_tables_pass_and_optional_links_may_be_empty(handmade_dataroot, tmp_path):
    root = _copy(handmade_dataroot, tmp_path)
    _edit(root, "sample_annotation", _first(visibility_token=""))
    nusc = open_nuscenes(root, V)
    assert nusc.sample and nusc.sample[0]["prev"] == ""
